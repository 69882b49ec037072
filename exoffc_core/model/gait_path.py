"""The desired foot path and the projection of the foot onto it (paper §3, Fig. 4; docs/formulation.md §Task space).

The path is a closed periodic cubic spline C(σ) in the path coordinate σ ∈ [0, L) [m], which is
arc length up to the spline's interpolation error (|C'| = 1 ± 3e-4 on the regularized
reference; the raw path's cusp makes it far from arc length there). Gait phase (fraction
of the gait cycle, 0 = initial contact) is carried along as a function of σ.

**Projection.** ``project`` is the global closest point: the nearest knots of the 1024-point
table (one per stretch of the path), then Newton on ½|P − C(σ)|² from each. ``track`` is what
a controller uses every sample: Newton started at the last σ, with the step per call bounded
in metres (``max_step``). Where two stretches of the path
come close (the raw path's forward tip, where late swing runs 0–3 mm from early stance) or
inside a turn (past its centre of curvature), the global closest point jumps between
stretches; ``track`` instead follows the local minimum that continues the last phase, so
t̂ and d never flip. ``is_ambiguous`` marks those places: a point whose distance to a second
stretch (another local minimum of the distance to the path) exceeds its distance to the
closest point by less than ``AMBIGUITY_MARGIN``, or for which 1 − κ d < ``MIN_FOCUS`` (near or
past the centre of curvature). Outside them ``track`` equals
``project``; inside them it is continuous.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from exoffc_core.errors import InvalidParameter, PathError
from exoffc_core.model import gait_data, path_kernels, speed_profile
from exoffc_core.model.kinematics import inverse_kinematics
from exoffc_core.model.path_geometry import Regularization, RegularizationReport, reference_curve, segments_cross
from exoffc_core.model.path_kernels import MIN_FOCUS
from exoffc_core.model.whole_step import WholeStep, whole_step_curve

AMBIGUITY_SEPARATION = 0.005
"""[m] along the path: a local minimum of the distance farther than this from the closest point
is another stretch (a smooth stretch has one minimum; the knots near it are within a few mm)."""
AMBIGUITY_MARGIN = 0.005
"""[m]: a second stretch this much farther than the closest point still makes the point ambiguous."""
DEFAULT_REGULARIZATION = Regularization()
"""The rounded reference (version 1): knee floor 10°, |κ| ≤ 50 1/m (docs/path.md §Regularization)."""
WHOLE_STEP = WholeStep()
"""The whole-step reference (version 2): the knee floor in task space at 13°, one heel-strike turn of |κ| ≤ 150 1/m
(docs/path.md §The whole-step reference)."""


@dataclasses.dataclass(frozen=True, slots=True)
class PathProjection:
    """Closest point of the path to a foot position, and the path frame O_p there."""

    point: np.ndarray
    """P_d in frame 0 [m], shape (2,)."""
    s: float
    """Path coordinate σ of P_d [m] (arc length from gait phase 0), in [0, L)."""
    phase: float
    """Gait phase of P_d, fraction of the cycle in [0, 1)."""
    t: np.ndarray
    """Unit tangent t̂ (increasing phase) in frame 0, shape (2,)."""
    n: np.ndarray
    """Unit normal n̂ = t̂ turned clockwise, in frame 0, shape (2,)."""
    d: float
    """Signed distance n̂·(P − P_d) [m]; > 0 inside the loop."""
    kappa: float
    """Signed curvature at P_d [1/m] (dt̂/dσ = κ n̂)."""
    speed: float
    """|dC/dσ| at P_d (1 up to interpolation error): converts σ̇ to metres per second."""


class GaitPath:
    """A closed desired foot path in the hip frame.

    Build with ``GaitPath.normative(...)`` or ``GaitPath.from_csv(...)``; the constructor takes
    points already uniform in arc length.

    Args:
        points: Closed curve samples [m], shape (N, 2), uniform in arc length, no repeated end.
        gait_phase: Gait phase of each sample, increasing in [0, 1), shape (N,).
        l1: Thigh length the path was built for [m].
        l2: Shank length the path was built for [m].
        source: Provenance text.
        report: What regularization did (None for a raw path).
        profile: How the natural speed profile is made from the path's timing (``model.speed_profile``).
        natural_timing_only: The reference is made for natural timing only (the whole-step reference): the law
            refuses a constant speed on it, and a cadence above ``highest_cadence`` (``control.gains.check_timing``).
        normal_acceleration: The highest c² κ [m/s²] the reference may ask at natural timing; it sets
            ``highest_cadence`` (None: no cadence limit of its own, as on the rounded reference).
    """

    def __init__(
        self,
        points: np.ndarray,
        gait_phase: np.ndarray,
        l1: float,
        l2: float,
        source: str,
        report: RegularizationReport | None = None,
        profile: speed_profile.SpeedProfileSettings = speed_profile.DEFAULT_SETTINGS,
        natural_timing_only: bool = False,
        normal_acceleration: float | None = None,
    ) -> None:
        self.natural_timing_only = natural_timing_only
        """Made for natural timing only (the whole-step reference): a constant speed is refused on it."""
        pts = np.asarray(points, dtype=float)
        closed = np.vstack([pts, pts[:1]])
        knots = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
        self.length = float(knots[-1])
        """L: length of the loop [m]."""
        self.l1, self.l2, self.source, self.report = float(l1), float(l2), source, report
        spline = CubicSpline(knots, closed, bc_type="periodic")
        self._knots = knots
        self._h = self.length / len(pts)
        phase_offset = np.append(np.asarray(gait_phase) - knots[:-1] / self.length, gait_phase[0])
        self._phase = CubicSpline(knots, phase_offset, bc_type="periodic")
        self.speed_shape_spline = speed_profile.shape_spline(knots, self._phase(knots[:-1], 1) + 1.0 / self.length,
                                                             profile)  # fmt: skip
        """g(σ) [m per cycle]: the shape of the natural speed profile c = cadence · g (``model.speed_profile``)."""
        position = np.transpose(spline.c, (1, 2, 0)).reshape(len(pts), 8)  # [x c0..c3, y c0..c3]
        coef = np.ascontiguousarray(np.hstack([position, speed_profile.profile_columns(self.speed_shape_spline)]))
        self._knot_table = np.ascontiguousarray(knots, dtype=float)
        for table in (coef, self._knot_table):
            table.setflags(write=False)
        self._n_seg = len(pts)
        self.spline_table = (coef, self._knot_table, 0, 0, self._n_seg, self._h, self.length)
        """The spline as ``path_kernels`` reads it: (coef, knots, segment base, knot base, segments, h, L); ``coef``
        holds C(σ)'s cubics and the speed profile's (``path_kernels.speed_shape``)."""
        self.phase_table = (self._knot_table, np.ascontiguousarray(self._phase.c.T), self._n_seg, self._h, self.length)
        """The gait phase as ``path_kernels.gait_phase_at`` reads it: (knots, phase coefficients, segments, h, L)."""
        self._table = pts
        self._table_s = knots[:-1]
        self.highest_cadence = None if normal_acceleration is None else self._cadence_at(normal_acceleration)
        """The highest cadence [gait cycles/s] the reference was made for: where c² κ first reaches its
        ``normal_acceleration`` round the loop (``model.whole_step``; None: no limit of its own)."""

    def _cadence_at(self, normal_acceleration: float) -> float:
        # c² κ = f² × centripetal(σ): the cadence at which its largest value, sampled 4 times per segment, is reached.
        s = np.linspace(0.0, self.length, 4 * self._n_seg, endpoint=False)
        return math.sqrt(normal_acceleration / max(self.centripetal(si) for si in s))

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def normative(
        cls,
        l1: float = 0.494,
        l2: float = 0.405,
        speed_group: str = "Free",
        thigh_convention: gait_data.ThighConvention = "thigh_vs_vertical",
        regularization: Regularization | WholeStep | None = DEFAULT_REGULARIZATION,
    ) -> GaitPath:
        """Reference path from the shipped normative angles (Schwartz 2008) for a leg l1, l2 [m].

        ``regularization=None`` gives the raw path (knee down to ≈4°, cusp at heel strike):
        kept for comparison, not for control.
        """
        _check_lengths(l1, l2)
        angles = gait_data.normative_angles(speed_group, thigh_convention)
        return cls.from_angles(angles, l1, l2, regularization)

    @classmethod
    def from_csv(
        cls,
        path: str | Path,
        l1: float = 0.494,
        l2: float = 0.405,
        regularization: Regularization | WholeStep | None = DEFAULT_REGULARIZATION,
    ) -> GaitPath:
        """Path from a user CSV of (cycle_pct, hip_flexion_deg, knee_flexion_deg) or of foot (x_m, y_m).

        Angle files: hip flexion is taken as the thigh angle from the vertical. Point files:
        the points are taken in gait order, the first at initial contact, and the loop is
        regularized in the same way, with gait phase ∝ arc length.
        """
        _check_lengths(l1, l2)
        kind, a, b = gait_data.read_user_csv(path)
        what = f"path file {str(path)!r}"
        if kind == "angles":
            if b is None:  # read_user_csv gives the knee column with every angle file
                raise PathError(f"{what}: no knee angles")
            angles = gait_data.angles_from_user_csv(a, b, what)
            if max(abs(angles.closure_gap[0]), abs(angles.closure_gap[1])) > math.radians(5.0):
                raise PathError(f"{what}: not a closed loop: the 100 % row differs from the 0 % row by more than 5°")
            if a[-1] < 100.0 and 100.0 - a[-1] > 3 * float(np.median(np.diff(a))):
                raise PathError(f"{what}: not a closed loop: the samples stop at {a[-1]} % of the cycle")
            return cls.from_angles(angles, l1, l2, regularization)
        xy = a
        steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        if np.any(steps == 0.0):
            raise PathError(f"{what}: two consecutive points coincide")
        gap = float(np.linalg.norm(xy[-1] - xy[0]))
        if gap == 0.0:
            xy = xy[:-1]
        elif gap > 3 * float(np.median(steps)):
            raise PathError(f"{what}: not a closed loop: last point is {gap * 1000:.1f} mm from the first")
        if np.any(np.linalg.norm(xy, axis=1) > l1 + l2):
            raise PathError(f"{what}: some points are out of reach of a leg with l1 + l2 = {l1 + l2:.3f} m")
        seg = np.linalg.norm(np.diff(np.vstack([xy, xy[:1]]), axis=0), axis=1)
        phase = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / np.sum(seg)
        q = inverse_kinematics(l1, l2, xy)
        angles = gait_data.GaitAngles(phase, np.pi - q[:, 0], q[:, 1], (0.0, 0.0), what)
        return cls.from_angles(angles, l1, l2, regularization)

    @classmethod
    def from_angles(
        cls, angles: gait_data.GaitAngles, l1: float, l2: float, regularization: Regularization | WholeStep | None
    ) -> GaitPath:
        """Path of the foot for joint angles over one gait cycle, for a leg l1, l2 [m], regularized."""
        report: RegularizationReport | None
        whole_step = isinstance(regularization, WholeStep)
        accel = None
        if isinstance(regularization, WholeStep):
            pts, phase, report = whole_step_curve(angles, l1, l2, regularization)
            profile = speed_profile.SpeedProfileSettings(smoothing=regularization.profile_smoothing)
            accel = regularization.normal_acceleration
        else:
            pts, phase, report = reference_curve(angles, l1, l2, regularization)
            profile = speed_profile.DEFAULT_SETTINGS
        if regularization is not None and segments_cross(pts):
            raise PathError(f"{angles.source}: the regularized path crosses itself; it cannot serve as a reference")
        label = angles.source + ("" if regularization is None else ", regularized") + (" (whole step)" * whole_step)
        return cls(pts, phase, l1, l2, label, report, profile, whole_step, accel)

    @property
    def segment_count(self) -> int:
        """Number of cubic segments of the periodic spline C(σ) (one per sample point)."""
        return self._n_seg

    @property
    def segment_length(self) -> float:
        """Nominal arc length of one segment, L / segment_count [m] (the first guess of a segment lookup)."""
        return self._h

    # -- evaluation ---------------------------------------------------------------------------
    def evaluate(self, s: float) -> tuple[float, float, float, float, float, float]:
        """C, C', C'' at σ (wrapped), as six floats: x, y [m], dx/dσ, dy/dσ, d²x/dσ², d²y/dσ² [1/m]."""
        return path_kernels.evaluate(*self.spline_table, float(s))

    def point(self, s: float) -> np.ndarray:
        """C(σ) [m], shape (2,)."""
        x, y, *_ = self.evaluate(s)
        return np.array([x, y])

    def gait_phase(self, s: float) -> float:
        """Gait phase at σ, in [0, 1)."""
        return path_kernels.gait_phase_at(*self.phase_table, float(s))

    def s_at_phase(self, phase: float) -> float:
        """σ [m] of the path point at gait phase ``phase`` (inverse of ``gait_phase``)."""
        target = phase % 1.0
        ph = np.mod(self._phase(self._table_s) + self._table_s / self.length, 1.0)
        k = int(np.argmin(np.abs(np.mod(ph - target + 0.5, 1.0) - 0.5)))
        return float(self._table_s[k])

    def sample(self, n: int = 512) -> np.ndarray:
        """n points along the loop [m], shape (n, 2), for drawing."""
        return np.array([self.point(s) for s in np.linspace(0.0, self.length, n, endpoint=False)])

    def speed_shape(self, s: float) -> tuple[float, float]:
        """The natural speed profile's shape at σ: g [m per cycle] and dg/dσ [1 per cycle] (c = cadence · g)."""
        return path_kernels.speed_shape(*self.spline_table, float(s))

    def curvature(self, s: float) -> float:
        """Signed curvature κ(σ) [1/m]."""
        _, _, dx, dy, ddx, ddy = self.evaluate(s)
        return -(dx * ddy - dy * ddx) / math.hypot(dx, dy) ** 3

    def centripetal(self, s: float) -> float:
        """The foot's acceleration normal to the path at σ walking the natural speed profile at one gait cycle per
        second, |κ| |Ṗ|² = |κ| (g |C'|)² [m/s²]; at cadence f it is f² times this (``model.whole_step``)."""
        g, _ = self.speed_shape(s)
        _, _, dx, dy, _, _ = self.evaluate(s)
        return abs(self.curvature(s)) * (g * math.hypot(dx, dy)) ** 2

    # -- projection ---------------------------------------------------------------------------
    def _newton(self, xy: np.ndarray, s0: float, max_step: float) -> PathProjection:
        px, py = float(xy[0]), float(xy[1])
        return self._frame(px, py, path_kernels.newton(*self.spline_table, px, py, float(s0), float(max_step)))

    def _frame(self, px: float, py: float, s: float) -> PathProjection:
        s_wrapped, x, y, tx, ty, d, kappa, sp = path_kernels.frame(*self.spline_table, px, py, float(s))
        return PathProjection(
            point=np.array([x, y]),
            s=s_wrapped,
            phase=self.gait_phase(s_wrapped),
            t=np.array([tx, ty]),
            n=np.array([ty, -tx]),
            d=d,
            kappa=kappa,
            speed=sp,
        )

    def _basins(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Knots that are local minima of the distance to ``xy`` (one per stretch), and their distances."""
        dist = np.sqrt(np.sum((self._table - xy) ** 2, axis=1))
        is_min = (dist <= np.roll(dist, 1)) & (dist <= np.roll(dist, -1))
        idx = np.flatnonzero(is_min)
        return idx, dist[idx]

    def project(self, xy: np.ndarray) -> PathProjection:
        """Global closest point of the path to ``xy`` [m] (any distance from the path).

        Newton is run from the nearest knot of every stretch within one knot spacing of the
        nearest, so a stretch passing between two knots of another cannot hide the true minimum.
        """
        xy = np.asarray(xy, dtype=float)
        idx, dist = self._basins(xy)
        candidates = idx[dist <= np.min(dist) + self._h]
        best = None
        for k in candidates:
            pr = self._newton(xy, float(self._table_s[k]), 1.5 * self._h)
            gap = math.hypot(xy[0] - pr.point[0], xy[1] - pr.point[1])
            if best is None or gap < best[0]:
                best = (gap, pr)
        assert best is not None
        return best[1]

    def track(self, xy: np.ndarray, s_prev: float, max_step: float = 0.01) -> PathProjection:
        """Closest point continuing the phase ``s_prev`` [m]: Newton from it, |Δσ| ≤ ``max_step`` [m]."""
        return self._newton(np.asarray(xy, dtype=float), float(s_prev), max_step)

    def _rivals(self, xy: np.ndarray, pr: PathProjection) -> np.ndarray:
        """Knots of the other stretches (farther than ``AMBIGUITY_SEPARATION`` along the path from ``pr``) whose
        distance to ``xy`` is within ``AMBIGUITY_MARGIN`` of the closest point's."""
        idx, dist = self._basins(xy)
        along = np.abs(self._table_s[idx] - pr.s)
        along = np.minimum(along, self.length - along)
        return idx[(along > AMBIGUITY_SEPARATION) & (dist < abs(pr.d) + AMBIGUITY_MARGIN)]

    def is_ambiguous(self, xy: np.ndarray) -> bool:
        """True where the closest point is ill-defined (see the module docstring)."""
        xy = np.asarray(xy, dtype=float)
        pr = self.project(xy)
        return bool(1.0 - pr.kappa * pr.d < MIN_FOCUS or len(self._rivals(xy, pr)) > 0)

    def seed(self, xy: np.ndarray, velocity: np.ndarray | None = None) -> PathProjection:
        """Where tracking starts (a run, an Arm, a pose reset) for a foot at ``xy`` moving at ``velocity`` [m/s].

        The global closest point, except where it is ambiguous (``is_ambiguous``) and the foot moves: there the
        nearest of the candidate stretches (the closest point's and its rivals') along which the foot moves forward,
        v·t̂ > 0, so that tracking continues the stretch the foot is walking on (at the forward tip, late swing
        rather than early stance while the foot still swings forward); the closest point when none does.
        """
        xy = np.asarray(xy, dtype=float)
        pr = self.project(xy)
        if velocity is None or not self.is_ambiguous(xy):
            return pr
        v = np.asarray(velocity, dtype=float)
        candidates = [pr] + [self._newton(xy, float(self._table_s[k]), 1.5 * self._h) for k in self._rivals(xy, pr)]
        forward = [c for c in candidates if float(v @ c.t) > 0.0]
        if not forward:
            return pr
        return min(forward, key=lambda c: math.hypot(xy[0] - c.point[0], xy[1] - c.point[1]))


def _check_lengths(l1: float, l2: float) -> None:
    for name, v in (("l1", l1), ("l2", l2)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.05 < v < 2.0):
            raise InvalidParameter(f"{name} must be a finite length in (0.05, 2) m, got {v!r}")
