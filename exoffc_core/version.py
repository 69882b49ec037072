"""The code a result came from: the package's version and, run from a git checkout, its commit.

Recordings and reports carry it, so a figure can be traced to the code that made it. The commit is read from
the checkout's ``.git`` (HEAD, then the branch's ref, loose or packed): no git program is run.
"""

from __future__ import annotations

import functools
import importlib.metadata
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent


@functools.cache
def code_version() -> dict[str, str | None]:
    """``{"package": "0.1.0", "commit": "f82ef69…" or None}`` (None: not run from a git checkout)."""
    try:
        package: str | None = importlib.metadata.version("exoffc")
    except importlib.metadata.PackageNotFoundError:
        package = None
    return {"package": package, "commit": _commit(_ROOT / ".git")}


def _commit(git: Path) -> str | None:
    try:
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref: "):
            return head if _is_sha(head) else None
        ref = head[5:]
        loose = git / ref
        if loose.is_file():
            sha = loose.read_text().strip()
            return sha if _is_sha(sha) else None
        for line in (git / "packed-refs").read_text().splitlines():
            sha, _, name = line.partition(" ")
            if name == ref and _is_sha(sha):
                return sha
    except OSError:
        return None
    return None


def _is_sha(text: str) -> bool:
    return len(text) == 40 and all(c in "0123456789abcdef" for c in text)
