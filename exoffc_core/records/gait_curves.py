"""Hip and knee flexion against % gait cycle, averaged over the cycles of a stretch of telemetry, beside the
reference the field tracked and the normative band.

The leg's hip flexion is its thigh angle plus the normative mean pelvic tilt at that % of the cycle (the
pelvis is not measured: ``gait_data.hip_flexion_from_thigh``), so it compares with the normative hip flexion as
the dashboard's gait plot does. The reference is the joint angles of P_d, the path point the field tracked,
by inverse kinematics (the knee-flexed branch): the regularized path's knee floor shows in it, so a knee that
follows the floor does not read as a deficit.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from exoffc_core.model.gait_data import hip_flexion_from_thigh, normative_table
from exoffc_core.model.kinematics import inverse_kinematics
from exoffc_core.runtime.telemetry import column

BIN_PCT = 2.0
"""Width of the % gait cycle bins the samples are averaged in (the normative data's own step)."""


@dataclasses.dataclass(frozen=True)
class GaitCurves:
    """One stretch's curves at ``pct`` (bin centres) [% gait cycle]; angles [deg]; NaN where a bin is empty."""

    pct: np.ndarray
    hip: np.ndarray
    knee: np.ndarray
    hip_reference: np.ndarray
    knee_reference: np.ndarray
    cycles: float
    """Gait cycles the stretch covers (its rows' phase advance)."""


def gait_curves(rows: np.ndarray, l1: float, l2: float, speed_group: str) -> GaitCurves:
    """The curves of telemetry ``rows`` (the leg's ``q``, the tracked ``p_d`` and its ``gait_phase``)."""
    edges = np.arange(0.0, 100.0 + BIN_PCT / 2, BIN_PCT)
    centres = 0.5 * (edges[:-1] + edges[1:])
    phase = column(rows, "gait_phase")
    ok = np.isfinite(phase)
    pct = phase[ok] * 100.0
    q = column(rows, "q")[ok]
    q_ref = inverse_kinematics(l1, l2, column(rows, "p_d")[ok])
    which = np.clip(np.digitize(pct, edges) - 1, 0, len(centres) - 1)
    count = np.bincount(which, minlength=len(centres)).astype(float)

    def mean(values: np.ndarray) -> np.ndarray:
        total = np.bincount(which, weights=values, minlength=len(centres))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / np.maximum(count, 1.0), np.nan)

    advance = np.diff(phase[ok])
    cycles = float(np.sum(np.where(advance < -0.5, advance + 1.0, advance))) if len(advance) else 0.0
    return GaitCurves(
        pct=centres,
        hip=mean(np.degrees(hip_flexion_from_thigh(q[:, 0], pct, speed_group))),
        knee=mean(np.degrees(q[:, 1])),
        hip_reference=mean(np.degrees(hip_flexion_from_thigh(q_ref[:, 0], pct, speed_group))),
        knee_reference=mean(np.degrees(q_ref[:, 1])),
        cycles=cycles,
    )


def normative_band(speed_group: str) -> dict[str, np.ndarray]:
    """The normative mean and one SD of hip and knee flexion [deg] at the data's own % gait cycle."""
    t = normative_table(speed_group)
    return {"pct": t["cycle_pct"], "hip": t["hip_flexion_deg"], "hip_sd": t["hip_flexion_sd_deg"],
            "knee": t["knee_flexion_deg"], "knee_sd": t["knee_flexion_sd_deg"]}  # fmt: skip
