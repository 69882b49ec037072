"""Export a recorded session: ``exoffc export RECORDING --format c3d|mot|csv``.

A recording is ``<name>.rows`` with its sidecar ``<name>.json`` (``runtime.recording_file``); RECORDING names one
of its files or a folder holding exactly one recording. The output goes beside it (``<name>.c3d``, ``<name>.mot``,
``<name>.csv``) unless given; it is written to a temporary file in the same folder and linked into place,
so a failed export leaves nothing behind, and an existing file is never overwritten. Exports carry no name of the
patient (a recording holds none).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Literal

from exoffc_core.conventions import LegSide
from exoffc_core.records.c3d_file import write_c3d
from exoffc_core.records.csv_file import write_csv
from exoffc_core.records.mot_file import write_mot
from exoffc_core.records.session_data import ExportError, session_data
from exoffc_core.runtime.recording_file import RecordingError, find_recording, load_recording

Format = Literal["c3d", "mot", "csv"]
FORMATS: tuple[Format, ...] = ("c3d", "mot", "csv")
_SUFFIX = {"c3d": ".c3d", "mot": ".mot", "csv": ".csv"}


def export_recording(target: Path, fmt: Format, out: Path | None = None, side: LegSide | None = None,
                     window: tuple[float, float] | None = None) -> Path:  # fmt: skip
    """Write the export (of the part ``window`` = (from, to) [s] when given) and return its path (refusing an
    existing one). ``side``: the leg the device drove (None: the recording's preset's ``leg_side``, else right).
    The CSV export is the recording's whole table."""
    if fmt not in FORMATS:
        raise ExportError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    try:
        paths = find_recording(target)
        recording = load_recording(paths.sidecar)
    except RecordingError as exc:
        raise ExportError(str(exc)) from None
    out = Path(out) if out is not None else paths.sidecar.with_name(paths.name + _SUFFIX[fmt])
    if out.exists():
        raise ExportError(f"{str(out)!r} exists; exports never overwrite: give another --out")
    if fmt == "csv":
        if window is not None:
            raise ExportError("the CSV export is the whole recording: --from and --to are for c3d and mot")
        return _atomic(out, lambda tmp: write_csv(recording, tmp))
    if side is None:
        side = recording_side(recording.settings)
    data = session_data(recording, side, window)
    if fmt == "c3d":
        return _atomic(out, lambda tmp: write_c3d(data, tmp))
    return _atomic(out, lambda tmp: write_mot(data, tmp, out.name))


def recording_side(settings: dict) -> LegSide:
    """The leg a recording's preset names (``Preset.leg_side``); right when it names none."""
    side = (settings.get("preset") or {}).get("leg_side")
    return "left" if side == "left" else "right"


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
