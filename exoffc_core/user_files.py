"""Reading a file from a directory a user points exoffc at (presets, studies), without trusting it.

- **Regular files only, opened without blocking:** a FIFO, a device or a socket under a preset's
  name would block a plain ``open`` (a FIFO with no writer) or a read forever; it is refused at once.
- **Size-capped before parsing:** at most ``max_bytes`` are read.
- **JSON with bounded nesting and no duplicate keys:** deeper than ``MAX_JSON_DEPTH`` is refused
  before the parser sees it (Python's parser would raise RecursionError), and an object that names a
  key twice is refused naming the key (the parser would keep the last silently).

Every refusal is an ``UnreadableFile`` (a ``ValueError``) that names the file and the reason.
"""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path
from typing import Any

import numpy as np

from exoffc_core.errors import ExoffcError

SAFE_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,62}$")
"""A name that is plainly one file or folder (a preset's, its sessions' folder): lower-case letters, digits, '-'
and '_', starting with a letter or digit, at most 63 characters."""
MAX_JSON_DEPTH = 64
"""Nesting of objects and arrays a file may have (a preset needs 4)."""
_STRINGS = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


class UnreadableFile(ExoffcError, ValueError):
    """A user's file that is not a regular file, too large, or not well-formed; nothing was read from it."""


def read_regular_file(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of ``path`` if it is a regular file of at most ``max_bytes``; never blocks on a FIFO."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise UnreadableFile(f"{path}: cannot be opened: {exc.strerror}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise UnreadableFile(f"{path}: not a regular file ({_kind(mode)})")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(max_bytes + 1)
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise UnreadableFile(f"{path}: larger than the {max_bytes} bytes allowed")
    return data


def parse_json(data: str | bytes, source: str, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """``json.loads`` of ``data``, refusing nesting deeper than ``max_depth`` and duplicate keys.

    NaN and Infinity tokens parse to floats (a schema refuses them, naming the field)."""
    raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data
    depth = json_depth(raw)
    if depth > max_depth:
        raise UnreadableFile(f"{source}: nested {depth} levels deep, more than the {max_depth} allowed")
    try:
        return json.loads(data, object_pairs_hook=_refuse_duplicates)
    except _DuplicateKey as exc:
        raise UnreadableFile(f"{source}: the key {exc.args[0]!r} appears twice in one object") from None
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as exc:
        raise UnreadableFile(f"{source}: not valid JSON: {exc}") from None


def json_depth(raw: bytes) -> int:
    """The deepest nesting of objects and arrays in JSON text ``raw`` (brackets inside strings do not count)."""
    code = np.frombuffer(_STRINGS.sub(b'""', raw), dtype=np.uint8)
    step = np.zeros(len(code), dtype=np.int64)
    step[(code == ord("{")) | (code == ord("["))] = 1
    step[(code == ord("}")) | (code == ord("]"))] = -1
    return int(np.cumsum(step).max(initial=0))


class _DuplicateKey(Exception):
    pass


def _refuse_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a device"),
                       (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket")):  # fmt: skip
        if test(mode):
            return name
    return "not a regular file"
