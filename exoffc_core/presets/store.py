"""``PresetStore``: preset files in one directory, with safe names, atomic writes and a change history.

- **Names** match ``NAME_PATTERN`` and must resolve inside the directory: no ``..``, no absolute
  paths, no separators, no NUL, no symlink that leads out.
- **Writes are atomic**: a temporary file in the same directory, flushed and fsynced, then renamed
  over the old one, so a crash mid-save leaves the old file whole. Saves of one preset are
  serialized by an exclusive lock (``fcntl.flock``), across processes too.
- **History**: each save appends what changed (field, old, new, when, who) to
  ``<name>.history.jsonl``; ``revert`` restores the previous saved version (kept as
  ``<name>.previous.json``), one step back.
- A file too large, malformed or of an unknown version raises ``PresetError``; nothing is applied
  and nothing is overwritten.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import fcntl
import json
import os
import tempfile
from pathlib import Path

from exoffc_core.presets.schema import (
    MAX_FILE_BYTES,
    Preset,
    PresetError,
    differences,
    dump_preset,
    parse_preset,
)
from exoffc_core.user_files import SAFE_NAME as NAME_PATTERN
from exoffc_core.user_files import UnreadableFile, parse_json, read_regular_file

ALIASES = {"paper": "paper-fig6"}
"""The core's gain-set names and the shipped presets share one namespace: ``paper`` is ``paper-fig6``."""
SUFFIX = ".json"
MAX_HISTORY_BYTES = 64 * 1024 * 1024
"""A change log larger than this is refused (one line per changed field per save: years of sessions)."""
RESERVED_SUFFIXES = (".history", ".previous")


def shipped_presets_dir() -> Path:
    """The repository's ``presets/`` (beside the package), or ``./presets`` for an installed copy."""
    env = os.environ.get("EXOFFC_PRESETS")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[2] / "presets"
    return here if here.is_dir() else Path.cwd() / "presets"


class PresetStore:
    """The presets in ``directory`` (created if missing)."""

    def __init__(self, directory: str | Path | None = None) -> None:
        self.directory = Path(directory) if directory is not None else shipped_presets_dir()
        self.directory.mkdir(parents=True, exist_ok=True)
        self._root = self.directory.resolve()

    # -- names ---------------------------------------------------------------------------------
    def path_of(self, name: str, suffix: str = SUFFIX) -> Path:
        """The file of preset ``name``; raises ``PresetError`` for any name that is not plainly a file here."""
        if not isinstance(name, str):
            raise PresetError(f"a preset name is a string, got {type(name).__name__}")
        name = ALIASES.get(name, name)
        if "\x00" in name or not NAME_PATTERN.fullmatch(name) or name.endswith(RESERVED_SUFFIXES):
            raise PresetError(
                f"preset name {name[:80]!r} is not allowed: use 1–63 lower-case letters, digits, '-' or '_'"
            )
        path = self.directory / f"{name}{suffix}"
        resolved = path.resolve()
        if resolved.parent != self._root:
            raise PresetError(f"preset {name!r} resolves outside the preset directory ({resolved})")
        return path

    def names(self) -> list[str]:
        """The presets here, sorted (files that are not presets are ignored)."""
        out = []
        for p in self.directory.glob(f"*{SUFFIX}"):
            stem = p.name[: -len(SUFFIX)]
            if (NAME_PATTERN.fullmatch(stem) and not stem.endswith(RESERVED_SUFFIXES) and p.is_file()
                    and p.resolve().parent == self._root):  # fmt: skip
                out.append(stem)
        return sorted(out)

    # -- reading -------------------------------------------------------------------------------
    def load(self, name: str) -> Preset:
        path = self.path_of(name)
        if path.is_symlink() and path.resolve().parent != self._root:
            raise PresetError(f"preset {name!r} is a symlink out of the preset directory")
        if not path.exists() and not path.is_symlink():
            raise PresetError(f"no preset {name!r} in {self.directory}")
        return parse_preset(read_user_file(path, f"preset {name!r}"), f"preset {name!r}")

    def history(self, name: str) -> list[dict]:
        """The change log of ``name``, oldest first (empty if never saved here)."""
        path = self.path_of(name, ".history.jsonl")
        if not path.exists():
            return []
        text = read_user_file(path, f"the history of {name!r}", MAX_HISTORY_BYTES).decode("utf-8", "replace")
        try:
            return [parse_json(line, f"the history of {name!r}") for line in text.splitlines() if line.strip()]
        except ValueError as exc:
            raise PresetError(f"the history of {name!r} cannot be read: {exc}") from None

    # -- writing -------------------------------------------------------------------------------
    def save(self, name: str, preset: Preset, who: str = "local", must_exist: bool | None = None,
             created_now: bool = False) -> Preset:  # fmt: skip
        """Write ``preset`` as ``name`` (its ``modified`` time set now) and log what changed; returns what was written.

        ``must_exist``: True to refuse creating, False to refuse overwriting (save as), None for either.
        ``created_now``: a new file's ``created`` is the write time, equal to ``modified`` (a preset saved as a
        new one), not the preset's own (a copy keeps it).
        """
        path = self.path_of(name)
        previous, history = self.path_of(name, ".previous.json"), self.path_of(name, ".history.jsonl")
        now = dt.datetime.now(dt.UTC).replace(microsecond=0)
        with self._locked(name):
            old = self._read_existing(path, name)
            if must_exist is True and old is None:
                raise PresetError(f"no preset {name!r} to save over (use save as)")
            if must_exist is False and old is not None:
                raise PresetError(f"preset {name!r} exists already: pick another name")
            # A new file keeps the preset's creation time, or takes the write time (one clock reading for both).
            created = old.created if old is not None else (now if created_now else preset.created)
            new = preset.model_copy(update={"modified": now, "created": created})
            text = dump_preset(new)
            parse_preset(text, f"preset {name!r}")  # what is written must read back
            if old is not None:
                self._atomic_write(previous, dump_preset(old))
            self._atomic_write(path, text)
            changes = differences(old, new) if old is not None else [("(created)", None, name)]
            entry = {"when": now.isoformat(), "who": who,
                     "changes": [{"field": f, "old": a, "new": b}
                                 for f, a, b in changes if f != "modified"]}  # fmt: skip
            with open(history, "a") as log:
                log.write(json.dumps(entry) + "\n")
                log.flush()
                os.fsync(log.fileno())
        return new

    def duplicate(self, name: str, new_name: str, who: str = "local") -> Preset:
        return self.save(new_name, self.load(name), who=who, must_exist=False)

    def delete(self, name: str) -> None:
        """Remove ``name`` and its history (the GUI asks for confirmation first)."""
        path = self.path_of(name)
        with self._locked(name):
            if not path.exists():
                raise PresetError(f"no preset {name!r} to delete")
            for p in (path, self.path_of(name, ".previous.json"), self.path_of(name, ".history.jsonl")):
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()

    def revert(self, name: str, who: str = "local") -> Preset:
        """Go back one step: the version saved before the last save becomes current (and is logged)."""
        previous = self.path_of(name, ".previous.json")
        if not previous.exists():
            raise PresetError(f"preset {name!r} has no earlier saved version to revert to")
        what = f"the previous version of {name!r}"
        old = parse_preset(read_user_file(previous, what), what)
        return self.save(name, old, who=f"{who} (revert)", must_exist=True)

    # -- mechanics -----------------------------------------------------------------------------
    def _read_existing(self, path: Path, name: str) -> Preset | None:
        if not path.exists():
            return None
        return self.load(name)

    @contextlib.contextmanager
    def _locked(self, name: str):
        self.path_of(name)  # the name check
        lock_path = self.directory / f".{ALIASES.get(name, name)}.lock"
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            raise PresetError(f"cannot lock preset {name!r}: {exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def _atomic_write(self, path: Path, text: str) -> None:
        fd, tmp = tempfile.mkstemp(dir=self.directory, prefix=f".{path.name}.", suffix=".tmp")
        try:
            os.fchmod(fd, 0o644)
            with os.fdopen(fd, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            _before_rename(tmp, path)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
        dir_fd = os.open(self.directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def _before_rename(tmp: str, path: Path) -> None:
    """Hook between writing the temporary file and renaming it (tests inject a crash here)."""


def read_user_file(path: Path, what: str, max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (never blocking on a FIFO); ``PresetError`` otherwise."""
    try:
        return read_regular_file(path, max_bytes)
    except UnreadableFile as exc:
        raise PresetError(f"{what}: {str(exc).removeprefix(f'{path}: ')} ({path})") from None
