"""A recorded session as an OpenSim motion file (``.mot``): the joint angles of the ``gait2392`` model.

OpenSim's Storage format: a header of ``key=value`` lines (the first line the file's name), ``endheader``, then a
tab-separated table whose first column is ``time`` [s]. The coordinates follow gait2392 (and its successors
Rajagopal 2015 and gait2354): ``hip_flexion_r`` positive in flexion, ``knee_angle_r`` **negative** in flexion
(its range is −120° … 10°), and ``pelvis_tilt`` = 0, since exoffc measures the thigh against the vertical
(hip flexion = thigh flexion with the pelvis level); ``_l`` for a left leg. Degrees (``inDegrees=yes``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from exoffc_core.records.session_data import SessionData

MODEL = "gait2392"


def coordinate_names(side: str) -> tuple[str, ...]:
    """The columns after ``time``: the pelvis tilt, then the leg's hip flexion and knee angle."""
    s = side[0].lower()
    return ("pelvis_tilt", f"hip_flexion_{s}", f"knee_angle_{s}")


def write_mot(data: SessionData, out: Path, name: str) -> None:
    """Write ``data`` to ``out`` (the caller makes it atomic); ``name`` is the header's first line."""
    table = np.column_stack([data.time, np.zeros(len(data.time)), np.degrees(data.hip_flexion),
                             -np.degrees(data.knee_flexion)])  # fmt: skip
    columns = ("time", *coordinate_names(data.side))
    with open(out, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(f"{name}\nversion=1\nnRows={len(table)}\nnColumns={len(columns)}\ninDegrees=yes\n")
        fh.write("endheader\n")
        fh.write("\t".join(columns) + "\n")
        np.savetxt(fh, table, delimiter="\t", fmt="%.8f")
