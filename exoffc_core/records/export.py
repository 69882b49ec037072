"""Export a recorded session: ``exoffc export RECORDING --format c3d|mot|csv``.

A recording is ``<name>.csv`` with its sidecar ``<name>.json`` (``runtime.recording``); RECORDING names the CSV or
a folder holding exactly one recording. The output goes beside it (``<name>.c3d``, ``<name>.mot``,
``<name>-export.csv``) unless given; it is written to a temporary file in the same folder and linked into place,
so a failed export leaves nothing behind, and an existing file is never overwritten. Exports carry no name of the
patient (a recording holds none).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from exoffc_core.records.c3d_file import write_c3d
from exoffc_core.records.mot_file import write_mot
from exoffc_core.records.session_data import ExportError, Side, session_data
from exoffc_core.runtime.recording import load_recording

Format = Literal["c3d", "mot", "csv"]
FORMATS: tuple[Format, ...] = ("c3d", "mot", "csv")
_SUFFIX = {"c3d": ".c3d", "mot": ".mot", "csv": "-export.csv"}


def find_recording(target: Path) -> Path:
    """The recording's CSV: ``target`` itself, or the one ``<name>.csv`` with a sidecar in the folder ``target``."""
    target = Path(target)
    if target.is_dir():
        found = sorted(p for p in target.glob("*.csv") if p.with_suffix(".json").is_file())
        if len(found) != 1:
            names = ", ".join(p.name for p in found) or "none"
            raise ExportError(f"{str(target)!r} must hold exactly one recording (<name>.csv with <name>.json); "
                              f"found {names}")  # fmt: skip
        return found[0]
    return target


def export_recording(target: Path, fmt: Format, out: Path | None = None, side: Side = "right",
                     window: tuple[float, float] | None = None) -> Path:  # fmt: skip
    """Write the export (of the part ``window`` = (from, to) [s] when given) and return its path (refusing an
    existing one). The CSV export is the recording's whole table."""
    if fmt not in FORMATS:
        raise ExportError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    csv_path = find_recording(target)
    out = Path(out) if out is not None else csv_path.with_name(csv_path.stem + _SUFFIX[fmt])
    if out.exists():
        raise ExportError(f"{str(out)!r} exists; exports never overwrite: give another --out")
    if fmt == "csv":
        if window is not None:
            raise ExportError("the CSV export is the whole recording: --from and --to are for c3d and mot")
        load_recording(csv_path)  # the CSV is exported only if it reads as a recording
        return _atomic(out, lambda tmp: shutil.copyfile(csv_path, tmp))
    recording = load_recording(csv_path)
    data = session_data(recording, side, window)
    if fmt == "c3d":
        return _atomic(out, lambda tmp: write_c3d(data, tmp))
    return _atomic(out, lambda tmp: write_mot(data, tmp, out.name))


def _atomic(out: Path, write: Callable[[Path], object]) -> Path:
    # The temporary name ends as the output does: ezc3d appends ".c3d" to a path that does not.
    fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=f".tmp{out.suffix}", dir=out.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.link(tmp, out)  # fails if out appeared meanwhile: never overwrites
    finally:
        tmp.unlink(missing_ok=True)
    return out
