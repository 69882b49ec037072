"""The recording's whole table as CSV text: one row per tick, vector fields expanded (``q_0, q_1``), floats as
``repr`` (so values, NaN and ±inf read back bit-exact), streamed from the rows on disk a block at a time."""

from __future__ import annotations

from pathlib import Path

from exoffc_core.runtime.recording_file import HEADER, Recording

BLOCK_ROWS = 4096
"""Rows formatted and written at a time (some 5 MB of text)."""


def write_csv(recording: Recording, path: Path) -> None:
    """Write the recording's rows (in this version's layout, ``recording_file.HEADER``) to ``path``."""
    rows = recording.rows
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(HEADER) + "\n")
        for start in range(0, len(rows), BLOCK_ROWS):
            block = rows[start : start + BLOCK_ROWS].tolist()
            fh.write("".join(",".join(map(repr, r)) + "\n" for r in block))
