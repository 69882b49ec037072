"""The reference's knee angle against the normative knee, mean ± 1 SD, at the normative data's own knots.

A reference keeps the normative foot in task space (its knots within millimetres), but near full extension a
millimetre of foot is several degrees of knee: the reach r(q2) = √(l1² + l2² + 2 l1 l2 cos q2) changes by
l1 l2 sin q2 / r per radian, 0.02 m/rad at 5°, so 1 mm is 3° of knee there. What the regularization does near heel
strike and in mid-stance (the knee floor, the turn that keeps late swing 10 mm from early stance) is much larger in
the knee than in the foot. This module says by how much, where a clinician reads it: the reference's knee at each
normative knot's gait phase (the path point of that phase, knee flexed, ``inverse_kinematics``) against the
normative mean and its across-subject SD (Schwartz 2008, ``gait_data.normative_table``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import brentq

from exoffc_core.model import gait_data
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.kinematics import inverse_kinematics


@dataclasses.dataclass(frozen=True)
class KneeAgainstNormative:
    """The reference's knee at the normative knots, and the normative mean and SD there (all in degrees, as the
    data file and a clinician give them)."""

    cycle_pct: np.ndarray
    """[% gait cycle] of the knots, 0 … 98 in 2 % steps (the data's 100 % row is its 0 % phase again)."""
    reference_deg: np.ndarray
    """The reference's knee flexion at each knot's gait phase [deg]."""
    mean_deg: np.ndarray
    """The normative mean knee flexion [deg]."""
    sd_deg: np.ndarray
    """One SD across subjects [deg]."""

    @property
    def z(self) -> np.ndarray:
        """(reference − mean) / SD at each knot."""
        return (self.reference_deg - self.mean_deg) / self.sd_deg

    @property
    def outside_one_sd(self) -> np.ndarray:
        """[% gait cycle] of the knots where the reference lies outside the mean ± 1 SD."""
        return self.cycle_pct[np.abs(self.z) > 1.0]

    @property
    def largest(self) -> tuple[float, float]:
        """The largest departure, (z, % gait cycle where it is)."""
        i = int(np.argmax(np.abs(self.z)))
        return float(self.z[i]), float(self.cycle_pct[i])


def point_at_phase(path: GaitPath, phase: float) -> np.ndarray:
    """The path point [m] at gait phase ``phase`` exactly: ``GaitPath.s_at_phase`` gives the nearest knot (1.5 mm
    apart: up to 4° of knee near extension), refined by root-finding on the gait phase within a knot either side (the
    knot itself where the phase does not pass ``phase`` there, as on a path whose phase is not increasing)."""
    s0, h = path.s_at_phase(phase), path.segment_length

    def ahead(s: float) -> float:  # the phase difference, wrapped to (-½, ½]
        return float((path.gait_phase(s) - phase + 0.5) % 1.0 - 0.5)

    lo, hi = s0 - h, s0 + h
    s = brentq(ahead, lo, hi, xtol=1e-9) if ahead(lo) < 0.0 < ahead(hi) else s0
    return path.point(s % path.length)


def knee_against_normative(path: GaitPath, speed_group: str = "Free") -> KneeAgainstNormative:
    """The knee of ``path`` (built for its own l1, l2) at the knots of ``speed_group``'s normative data."""
    table = gait_data.normative_table(speed_group)
    knots = table["cycle_pct"] < 100.0
    pct = table["cycle_pct"][knots]
    points = np.array([point_at_phase(path, c / 100.0) for c in pct])
    knee = np.degrees(inverse_kinematics(path.l1, path.l2, points)[:, 1])
    return KneeAgainstNormative(pct, knee, table["knee_flexion_deg"][knots], table["knee_flexion_sd_deg"][knots])
