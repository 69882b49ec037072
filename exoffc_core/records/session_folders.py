"""Where the dashboard keeps its sessions: one folder per preset, one folder per session, and an index.

    <root>/<preset name>/<start, UTC, 2026-12-25T08-30-00Z>/session.rows, .json, .events.jsonl (the recording)
    <root>/<preset name>/sessions.jsonl                     one line per session that ended (``SessionEntry``)

Preset names are the store's (``user_files.SAFE_NAME``: lower-case letters, digits, ``-`` and ``_``), so
they are plain folder names; the folders hold the pseudonymous preset name and patient id only. A session folder
is created exclusively (a second session in the same second gets ``-2``); nothing in it is ever overwritten.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import time
from pathlib import Path
from typing import Any

from exoffc_core.errors import ExoffcError
from exoffc_core.user_files import SAFE_NAME, UnreadableFile, read_regular_file

INDEX = "sessions.jsonl"
INDEX_MAX_BYTES = 16 * 2**20


class SessionFolderError(ExoffcError):
    """A session folder or index cannot be made or read (a bad preset name, a damaged index)."""


def _preset_folder(root: Path, preset_name: str) -> Path:
    if not isinstance(preset_name, str) or not SAFE_NAME.fullmatch(preset_name):
        raise SessionFolderError(f"{preset_name!r} is not a preset name (lower-case letters, digits, '-' and '_')")
    return Path(root) / preset_name


def new_session_folder(root: Path, preset_name: str, started: dt.datetime) -> Path:
    """Create and return the folder of a session of ``preset_name`` started at ``started`` (aware, any zone)."""
    base = _preset_folder(root, preset_name)
    base.mkdir(parents=True, exist_ok=True)
    stamp = started.astimezone(dt.UTC).strftime("%Y-%m-%dT%H-%M-%SZ")
    for k in range(1, 100):
        folder = base / (stamp if k == 1 else f"{stamp}-{k}")
        try:
            folder.mkdir()
            return folder
        except FileExistsError:
            continue
    raise SessionFolderError(f"no free session folder for {stamp} in {str(base)!r}")


def append_index(root: Path, preset_name: str, entry: dict[str, Any]) -> None:
    """Add one session's line to the preset's index (appended whole, then flushed to the disk)."""
    path = _preset_folder(root, preset_name) / INDEX
    path.parent.mkdir(parents=True, exist_ok=True)
    line = (json.dumps(entry, sort_keys=True) + "\n").encode("utf-8")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_CLOEXEC, 0o644)
    try:
        view = memoryview(line)
        while view:
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    finally:
        os.close(fd)


def read_index(root: Path, preset_name: str) -> list[dict[str, Any]]:
    """The preset's sessions, oldest first (a line cut short by a crash, or not JSON, is skipped)."""
    path = _preset_folder(root, preset_name) / INDEX
    return read_index_file(path) if path.exists() else []


def read_index_file(path: Path) -> list[dict[str, Any]]:
    """The sessions of one index file (``read_index``)."""
    try:
        raw = read_regular_file(path, INDEX_MAX_BYTES)
    except UnreadableFile as exc:
        raise SessionFolderError(str(exc)) from None
    out = []
    for line in raw.split(b"\n"):
        try:
            entry = json.loads(line)
        except ValueError:
            continue
        if isinstance(entry, dict):
            out.append(entry)
    return out


def unfiled_sessions(
    root: Path, recording_name: str, quiet_s: float, now: float | None = None
) -> list[tuple[str, Path]]:
    """(preset name, folder) of the session folders under ``root`` that hold a recording ``recording_name`` but have
    no line in their preset's index, and whose files have not changed for ``quiet_s`` seconds (by ``now``, a
    ``time.time()``; default: now): what a dashboard that stopped without ending its session (killed, a power cut)
    left behind. Oldest first, by folder name (the start time). A damaged index hides nothing: its folders are
    skipped, as its sessions cannot be told apart."""
    root, now = Path(root), time.time() if now is None else now
    out: list[tuple[str, Path]] = []
    if not root.is_dir():
        return out
    for preset in sorted(p for p in root.iterdir() if p.is_dir() and SAFE_NAME.fullmatch(p.name)):
        try:
            filed = {e.get("folder") for e in read_index(root, preset.name)}
        except SessionFolderError:
            continue
        for folder in sorted(f for f in preset.iterdir() if f.is_dir() and f.name not in filed):
            files = [f for f in folder.iterdir() if f.is_file()]
            if not any(f.name == f"{recording_name}.json" for f in files):
                continue
            if now - max(f.stat().st_mtime for f in files) >= quiet_s:
                out.append((preset.name, folder))
    return out
