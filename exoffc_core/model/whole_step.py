"""The whole-step reference (regularization version 2; docs/path.md §The whole-step reference).

The rounded reference (``path_geometry``, version 1) raises the knee to its floor with the thigh fixed and rounds
the whole loop to |κ| ≤ 50 1/m, so that one constant speed can go round it. That pulls the heel-strike tip back by
about 5 cm. With natural timing the foot is slow where the loop turns tightly, so the turn can stay tight. This
reference keeps the normative step:

1. **The knee floor in task space.** The foot's distance from the hip is bounded by the reach r(q2_min) of a knee
   flexed to the floor, r(q2) = √(l1² + l2² + 2 l1 l2 cos q2), softly (a smooth min over ``floor_softness``
   metres): each point moves along its ray from the hip, by at most r(raw knee) − r(q2_min), a few millimetres, where
   raising q2 with q1 fixed moves the heel-strike point by about 4 cm.
2. **One turn at heel strike.** Late swing and early stance run on top of each other in front (0–3 mm apart). Only
   there, the tangent angle is smoothed by a Gaussian whose width is ``tip_width`` at initial contact (gait phase 0)
   and falls off as a Gaussian of ``tip_spread`` along the loop; the curve is rebuilt from mid-stance with the
   closure gap absorbed in mid swing (``path_geometry.smooth_turning``). The width is the narrowest (bisection) for
   which |κ| ≤ ``tip_curvature`` everywhere and the two stretches stay ``min_branch_gap`` apart.
3. **The profile keeps the data's slow turn.** The natural speed profile of this reference is floored but not
   smoothed (``profile_smoothing``), so the foot goes through the tight turn as slowly as the normative timing has it.

``tip_curvature`` (150 1/m, a turn of radius 6.7 mm) is what keeps the closest point unique for a foot up to
1/(2 κ) = 3.3 mm off the path at the turn, about twice the 1.5 mm tracking target; a wider turn moves the
heel-strike and late-swing knots farther (the table in docs/path.md).

**The highest cadence.** At cadence f the foot's acceleration normal to the path is c² κ = f² g(σ)² κ(σ). One
path serves every cadence, so the reference states the highest it was made for (``GaitPath.highest_cadence``): the
cadence at which c² κ first reaches ``normal_acceleration`` somewhere round the loop. The default, 12.5 m/s², is
what the rounded reference was made for (0.5 m/s round |κ| ≤ 50 1/m). On the Table 1 leg's whole step that is
51.3 steps/min, set in late swing (gait phase 0.95, κ ≈ 118 1/m, the data's own curve as the foot comes down),
not at the turn: widening the turn raises it there (the foot goes faster through a wider turn; docs/path.md), so
the shape is left as the data has it and a faster cadence is refused (``control.gains.check_timing``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from exoffc_core.errors import InvalidParameter, PathError
from exoffc_core.model.gait_data import GaitAngles
from exoffc_core.model.path_geometry import (
    ARC_SAMPLES,
    BRANCH_SEPARATION,
    DENSE_SAMPLES,
    RegularizationReport,
    branch_gap,
    foot_curve,
    periodic_angles,
    regularization_report,
    resample_by_arc_length,
    smooth_turning,
    soft_floor,
    spectral_curvature,
)

_MAX_TIP_WIDTH = 0.06


@dataclasses.dataclass(frozen=True)
class WholeStep:
    """How the whole-step reference is made from the normative angles (module docstring)."""

    knee_floor: float = math.radians(13.0)
    """q2_min [rad]: the foot stays within the reach of a knee flexed this much (default 13°)."""
    floor_softness: float = 0.0026
    """[m]: width of the smooth min on the foot's distance from the hip (about 3° of knee flexion at 13°)."""
    tip_curvature: float = 150.0
    """[1/m]: bound on |κ| reached by the heel-strike turn (default 150 1/m)."""
    tip_spread: float = 0.02
    """[m of arc length]: how far from initial contact the turn's smoothing reaches (Gaussian fall-off)."""
    min_branch_gap: float = 0.010
    """[m]: the least distance between stretches of the loop more than 10 cm apart along it."""
    profile_smoothing: float = 0.0
    """[m of σ]: the natural speed profile's smoothing on this reference (``SpeedProfileSettings.smoothing``; the
    rounded reference's is 20 mm). 0: the foot stays as slow through the tight turn as the data. Smoothed over
    20 mm, the turn's speed rises, and the hip torque with it (170 against 66 N·m at 42 steps/min; docs/path.md)."""
    normal_acceleration: float = 12.5
    """[m/s²]: the highest c² κ the reference may ask; it sets the highest cadence (module docstring)."""
    anchor_phase: float = 0.30
    """Gait phase (mid-stance) where the rebuilt curve starts, unmoved."""
    absorb_phases: tuple[float, float] = (0.66, 0.86)
    """Gait phases (mid swing) over which the closure gap of the turn's smoothing is absorbed."""

    def __post_init__(self) -> None:
        if not (math.radians(3.0) <= self.knee_floor < math.radians(60.0)):
            raise InvalidParameter(f"knee_floor must be in [3°, 60°), got {math.degrees(self.knee_floor):.3g}°")
        if not (0.0 < self.floor_softness <= 0.02):
            raise InvalidParameter(f"floor_softness must be in (0, 0.02] m, got {self.floor_softness!r}")
        if not (20.0 <= self.tip_curvature <= 1e3):
            raise InvalidParameter(f"tip_curvature must be in [20, 1000] 1/m, got {self.tip_curvature!r}")
        if not (0.005 <= self.tip_spread <= 0.2):
            raise InvalidParameter(f"tip_spread must be in [0.005, 0.2] m, got {self.tip_spread!r}")
        if not (0.0 <= self.profile_smoothing <= 0.2):
            raise InvalidParameter(f"profile_smoothing must be in [0, 0.2] m, got {self.profile_smoothing!r}")
        if not (1.0 <= self.normal_acceleration <= 100.0):
            raise InvalidParameter(f"normal_acceleration must be in [1, 100] m/s², got {self.normal_acceleration!r}")
        if not (0.0 <= self.min_branch_gap <= 0.05):
            raise InvalidParameter(f"min_branch_gap must be in [0, 0.05] m, got {self.min_branch_gap!r}")


def reach(l1: float, l2: float, knee: float) -> float:
    """|P| [m]: the foot's distance from the hip with the knee flexed by ``knee`` [rad] (law of cosines)."""
    return math.sqrt(l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * math.cos(knee))


def floor_in_task_space(points: np.ndarray, radius: float, softness: float) -> np.ndarray:
    """Each point moved along its ray from the hip to a distance smooth-min(|P|, radius) (within ``radius``)."""
    rho = np.linalg.norm(points, axis=1)
    bounded = -soft_floor(-rho, -radius, softness)
    return points * (bounded / rho)[:, None]


def tip_widths(phase: np.ndarray, length: float, width: float, spread: float) -> np.ndarray:
    """The turn's smoothing width at each sample [m]: ``width`` at gait phase 0, a Gaussian fall-off of ``spread``."""
    n = len(phase)
    i_tip = int(np.argmin(np.abs(np.mod(phase + 0.5, 1.0) - 0.5)))
    along = np.abs(np.arange(n) - i_tip) * (length / n)
    along = np.minimum(along, length - along)
    return width * np.exp(-0.5 * (along / spread) ** 2)


def _turn(pts: np.ndarray, ph: np.ndarray, length: float, width: float, ws: WholeStep):
    widths = tip_widths(ph, length, width, ws.tip_spread)
    return resample_by_arc_length(smooth_turning(pts, ph, length, widths, ws.anchor_phase, ws.absorb_phases), ph,
                                  ARC_SAMPLES)  # fmt: skip


def _acceptable(pts: np.ndarray, length: float, ws: WholeStep) -> bool:
    # 2 % below the bound, so the spline fitted through these samples stays under it.
    kappa_ok = np.max(np.abs(spectral_curvature(pts, length))) <= 0.98 * ws.tip_curvature
    return bool(kappa_ok and branch_gap(pts, BRANCH_SEPARATION) >= ws.min_branch_gap)


def whole_step_curve(
    angles: GaitAngles, l1: float, l2: float, ws: WholeStep
) -> tuple[np.ndarray, np.ndarray, RegularizationReport]:
    """Foot curve of the whole-step reference (``ARC_SAMPLES`` points uniform in arc length), its gait phase, and
    what was done (``RegularizationReport``; ``smoothing_width`` is the turn's width at initial contact)."""
    phase = np.arange(DENSE_SAMPLES) / DENSE_SAMPLES
    thigh, knee = periodic_angles(angles, phase)
    raw = foot_curve(l1, l2, thigh, knee)
    floored = floor_in_task_space(raw, reach(l1, l2, ws.knee_floor), ws.floor_softness)
    pts, ph, length = resample_by_arc_length(floored, phase, ARC_SAMPLES)
    width = 0.0
    if not _acceptable(pts, length, ws):
        lo, hi, best = 0.0, _MAX_TIP_WIDTH, None
        while hi - lo > 2e-5:
            mid = 0.5 * (lo + hi)
            cand_pts, cand_ph, cand_len = _turn(pts, ph, length, mid, ws)
            if _acceptable(cand_pts, cand_len, ws):
                hi, best = mid, (cand_pts, cand_ph)
            else:
                lo = mid
        if best is None:
            raise PathError(
                f"{angles.source}: no heel-strike turn up to {_MAX_TIP_WIDTH * 1000:.0f} mm wide keeps |κ| ≤ "
                f"{ws.tip_curvature:g} 1/m with the stretches {ws.min_branch_gap * 1000:g} mm apart"
            )
        pts, ph, width = best[0], best[1], hi
    return pts, ph, regularization_report(raw, knee, pts, l1, l2, width)
