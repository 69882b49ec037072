"""Building the reference foot path: from gait angles to a regular closed curve (docs/path.md).

The raw normative path cannot serve as is (docs/formulation.md, findings): its knee nearly
straightens at heel strike (q2 ≈ 4°, J singular), it has a cusp there (κ ≈ 10⁶ 1/m) and its
swing and stance stretches cross near the forward tip. The regularized reference fixes
this in three documented steps:

1. **Close** the 0/100 % gap (``gait_data``: linear drift removal) and interpolate the
   angles with a periodic cubic spline in gait phase.
2. **Floor the knee**: q2 ← smooth_max(q2, q2_min) = ½(q2 + q2_min + √((q2 − q2_min)² + w²)),
   which is ≥ q2_min everywhere, smooth, and within w²/(4(q2 − q2_min)) of q2 away from the floor.
3. **Smooth geometrically**: the tangent angle of the foot curve, sampled uniformly in arc
   length, is convolved (circularly) with the narrowest Gaussian that brings max |κ| down to
   κ_max; the curve is rebuilt from it with stance unmoved and the closure gap absorbed in
   swing (``smooth_turning``). At the forward tip, where late swing and early stance run on top
   of each other, this opens the reversal into a turn of radius ≥ 1/κ_max by lifting late swing.

Every step is a pure function of its inputs; ``RegularizationReport`` records what each did.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from exoffc_core.errors import InvalidParameter, PathError
from exoffc_core.model.gait_data import GaitAngles
from exoffc_core.model.kinematics import inverse_kinematics

DENSE_SAMPLES = 4000
ARC_SAMPLES = 1024
BRANCH_SEPARATION = 0.10
"""[m] along the loop: two samples this far apart belong to different stretches (``branch_gap``)."""


@dataclasses.dataclass(frozen=True)
class Regularization:
    """How the raw normative path is made into a usable reference."""

    knee_floor: float = math.radians(10.0)
    """q2_min [rad]: minimum knee flexion of the reference (default 10°)."""
    knee_floor_softness: float = math.radians(3.0)
    """w [rad]: width of the smooth floor."""
    max_curvature: float = 50.0
    """κ_max [1/m]: bound on |κ| reached by smoothing the tangent angle (default 50 1/m)."""
    anchor_phase: float = 0.30
    """Gait phase (mid-stance) where the smoothed curve is re-integrated from, unmoved."""
    absorb_phases: tuple[float, float] = (0.66, 0.86)
    """Gait phases (mid to late swing, foot lifted) over which the smoothing's closure gap is absorbed."""

    def __post_init__(self) -> None:
        if not (0.0 <= self.knee_floor < math.radians(60.0)):
            raise InvalidParameter(f"knee_floor must be in [0°, 60°), got {math.degrees(self.knee_floor):.3g}°")
        if not (self.knee_floor_softness > 0.0):
            raise InvalidParameter(f"knee_floor_softness must be > 0 rad, got {self.knee_floor_softness!r}")
        if not (5.0 <= self.max_curvature <= 1e4):
            raise InvalidParameter(f"max_curvature must be in [5, 1e4] 1/m, got {self.max_curvature!r}")


@dataclasses.dataclass(frozen=True)
class RegularizationReport:
    """What regularization did, in numbers."""

    min_knee_raw: float
    """Minimum knee flexion of the raw path [rad]."""
    min_knee: float
    """Minimum knee flexion of the reference, by inverse kinematics of the final curve [rad]."""
    smoothing_width: float
    """Standard deviation of the Gaussian smoothing kernel [m] (0: none needed)."""
    max_curvature_raw: float
    """max |κ| of the raw path [1/m]."""
    max_deviation_from_raw: float
    """Largest distance from a reference point to the raw path [m] (one-sided Hausdorff)."""
    min_reach_margin: float
    """Smallest (l1 + l2) − |P| along the reference [m]."""
    min_branch_gap: float
    """Closest approach of two stretches of the reference more than 10 cm apart along it [m]."""


def periodic_angles(angles: GaitAngles, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Thigh and knee [rad] at gait phases ``phase`` by periodic cubic splines of the samples."""
    ph = np.append(angles.phase, 1.0)
    th = CubicSpline(ph, np.append(angles.thigh, angles.thigh[0]), bc_type="periodic")
    kn = CubicSpline(ph, np.append(angles.knee, angles.knee[0]), bc_type="periodic")
    p = np.mod(phase, 1.0)
    return th(p), kn(p)


def soft_floor(x: np.ndarray, floor: float, width: float) -> np.ndarray:
    """Smooth max(x, floor): ½(x + f + √((x − f)² + w²)) ≥ max(x, f)."""
    return 0.5 * (x + floor + np.sqrt((x - floor) ** 2 + width**2))


def foot_curve(l1: float, l2: float, thigh: np.ndarray, knee: np.ndarray) -> np.ndarray:
    """Foot points (N, 2) [m] from thigh-from-vertical and knee flexion [rad] (q1 = π − thigh)."""
    q1 = np.pi - thigh
    return np.stack([l1 * np.sin(q1) + l2 * np.sin(q1 + knee), l1 * np.cos(q1) + l2 * np.cos(q1 + knee)], axis=-1)


def resample_by_arc_length(points: np.ndarray, values: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Resample a closed polyline at n points uniform in arc length.

    ``values`` (N,) is carried along (linearly interpolated; it must be continuous and
    periodic up to an added integer, e.g. unwrapped gait phase). Returns (points (n, 2),
    values (n,), length [m]).
    """
    closed = np.vstack([points, points[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(cum[-1])
    vals = np.append(values, values[0] + 1.0)
    s = np.linspace(0.0, length, n, endpoint=False)
    out = np.stack([np.interp(s, cum, closed[:, 0]), np.interp(s, cum, closed[:, 1])], axis=-1)
    return out, np.interp(s, cum, vals), length


def spectral_curvature(points: np.ndarray, length: float) -> np.ndarray:
    """Signed curvature κ [1/m] (dt̂/ds = κ n̂, n̂ = t̂ turned clockwise) of a closed curve sampled uniformly."""
    n = len(points)
    k = np.fft.fftfreq(n, d=length / n) * 2 * np.pi
    z = np.fft.fft(points, axis=0)
    d1 = np.real(np.fft.ifft(1j * k[:, None] * z, axis=0))
    d2 = np.real(np.fft.ifft(-(k[:, None] ** 2) * z, axis=0))
    # Clockwise-positive turning: κ = (x' y'' − y' x'') · (−1) / |r'|³
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return -cross / np.linalg.norm(d1, axis=1) ** 3


def unwrapped_tangent_angle(seg: np.ndarray) -> np.ndarray:
    """Tangent angle (clockwise from +y) of the segments of a simple closed curve, unwrapped so
    that it turns by exactly +2π (clockwise loop) or −2π in all.

    At a reversal of direction the step is close to ±π and plain unwrapping may take the wrong
    sign; the largest step is then turned the other way, which is what makes the total right.
    """
    theta = np.unwrap(np.arctan2(seg[:, 0], seg[:, 1]))
    closing = np.mod(theta[0] - theta[-1] + np.pi, 2 * np.pi) - np.pi
    total = theta[-1] - theta[0] + closing
    # Shoelace area of the polygon, negative for a clockwise loop with x right and y up.
    pts = np.cumsum(seg, axis=0)
    area = 0.5 * np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
    expected = 2 * np.pi if area < 0 else -2 * np.pi
    error = np.round((total - expected) / (2 * np.pi))
    if error != 0:
        steps = np.diff(theta)
        k = int(np.argmax(np.abs(steps)))
        theta[k + 1 :] -= 2 * np.pi * error
    return theta


def gaussian_smooth_periodic(values: np.ndarray, spacing: float, width: float | np.ndarray) -> np.ndarray:
    """Circular Gaussian smoothing of samples ``spacing`` [m] apart, of standard deviation ``width`` [m].

    A float smooths every sample alike (by FFT; 0 returns a copy). An array (one width per sample) smooths each
    sample with its own width, normalised over the loop, and leaves unchanged the samples whose width is below a
    fifth of the spacing. The one implementation: the paths' tangent angle and the speed profile both call it.
    """
    n = len(values)
    if np.ndim(width) == 0:
        if float(width) == 0.0:
            return np.array(values, dtype=float)
        freq = np.fft.rfftfreq(n, d=spacing)
        kernel = np.exp(-0.5 * (2.0 * np.pi * freq * float(width)) ** 2)  # the Gaussian's Fourier transform
        return np.fft.irfft(np.fft.rfft(values) * kernel, n)
    widths = np.asarray(width, dtype=float)
    out = np.array(values, dtype=float)
    rows = np.flatnonzero(widths > 0.2 * spacing)
    if rows.size:
        offset = (np.arange(n)[None, :] - rows[:, None]) * spacing
        offset = (offset + 0.5 * n * spacing) % (n * spacing) - 0.5 * n * spacing
        weights = np.exp(-0.5 * (offset / widths[rows, None]) ** 2)
        out[rows] = weights @ values / np.sum(weights, axis=1)
    return out


def smooth_turning(
    points: np.ndarray,
    phase: np.ndarray,
    length: float,
    width: float | np.ndarray,
    anchor: float,
    absorb: tuple[float, float],
) -> np.ndarray:
    """Gaussian smoothing of the tangent angle θ(s) (std ``width`` [m] of arc length), curve rebuilt from it.

    Smoothing θ (rather than positions) bounds κ = dθ/ds even across a reversal of direction,
    where position smoothing would make the speed vanish. ``width`` is one width for the whole loop, or one per
    sample of ``points`` (``gaussian_smooth_periodic``), which smooths one stretch only. The curve is re-integrated
    from the point at gait phase ``anchor``, which keeps its place; the closure gap that the smoothing
    leaves is removed by a cosine ramp over the gait phases ``absorb`` (in integration order), so
    every point outside the ramp keeps its shape and only the stretch inside it is displaced.
    """
    n = len(points)
    h = length / n
    i0 = int(np.argmin(np.abs(np.mod(phase - anchor + 0.5, 1.0) - 0.5)))
    pts = np.roll(points, -i0, axis=0)
    ph = np.mod(np.roll(phase, -i0), 1.0)
    seg = np.roll(pts, -1, axis=0) - pts
    theta = unwrapped_tangent_angle(seg)
    turns = np.round((theta[-1] - theta[0]) / (2 * np.pi))
    s = np.arange(n) * h
    periodic = theta - 2 * np.pi * turns * s / length
    rolled_width = width if np.ndim(width) == 0 else np.roll(np.asarray(width, dtype=float), -i0)
    smoothed = gaussian_smooth_periodic(periodic, h, rolled_width) + 2 * np.pi * turns * s / length
    steps = h * np.stack([np.sin(smoothed), np.cos(smoothed)], axis=-1)
    rebuilt = pts[0] + np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])
    gap = rebuilt[-1] - pts[0]
    order = np.mod(ph - ph[0], 1.0)
    o0, o1 = np.mod(absorb[0] - ph[0], 1.0), np.mod(absorb[1] - ph[0], 1.0)
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.clip((order - o0) / (o1 - o0), 0.0, 1.0))
    return np.roll(rebuilt[:-1] - ramp[:, None] * gap, i0, axis=0)


def smooth_to_curvature(
    points: np.ndarray, phase: np.ndarray, reg: Regularization
) -> tuple[np.ndarray, np.ndarray, float]:
    """Narrowest turning-angle smoothing (bisection on its width) that gives max |κ| ≤ κ_max.

    Returns (points, phase, width [m]), resampled uniformly in arc length.
    """
    pts, ph, length = resample_by_arc_length(points, phase, ARC_SAMPLES)
    if np.max(np.abs(spectral_curvature(pts, length))) <= reg.max_curvature:
        return pts, ph, 0.0
    lo, hi, best = 0.0, 0.2, None
    while hi - lo > 2e-5:
        mid = 0.5 * (lo + hi)
        cand = smooth_turning(pts, ph, length, mid, reg.anchor_phase, reg.absorb_phases)
        cand_pts, cand_ph, cand_len = resample_by_arc_length(cand, ph, ARC_SAMPLES)
        # 2 % below the bound, so the spline fitted through these samples stays under it.
        if np.max(np.abs(spectral_curvature(cand_pts, cand_len))) <= 0.98 * reg.max_curvature:
            hi, best = mid, (cand_pts, cand_ph)
        else:
            lo = mid
    if best is None:
        raise PathError(f"cannot bound the path curvature to {reg.max_curvature} 1/m by smoothing")
    return best[0], best[1], hi


def _orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])


def segments_cross(points: np.ndarray) -> bool:
    """True when the closed polyline crosses itself (any two non-adjacent segments intersect).

    Only segments whose midpoints lie within the longest segment's length of each other can
    meet (each point of a segment is within half its length of its midpoint), so a k-d tree
    gives the candidate pairs and the exact orientation test decides.
    """
    a = np.asarray(points, dtype=float)
    b = np.roll(a, -1, axis=0)
    n = len(a)
    lengths = np.linalg.norm(b - a, axis=1)
    pairs = cKDTree(0.5 * (a + b)).query_pairs(float(np.max(lengths)) * (1.0 + 1e-9) + 1e-15, output_type="ndarray")
    if pairs.size == 0:
        return False
    i, j = np.sort(pairs, axis=1).T
    keep = (j - i >= 2) & ~((i == 0) & (j == n - 1))
    i, j = i[keep], j[keep]
    d1 = _orient(a[i], b[i], a[j])
    d2 = _orient(a[i], b[i], b[j])
    d3 = _orient(a[j], b[j], a[i])
    d4 = _orient(a[j], b[j], b[i])
    return bool(np.any((d1 * d2 < 0) & (d3 * d4 < 0)))


def _point_segment_distance(p: np.ndarray, a: np.ndarray, ab: np.ndarray) -> np.ndarray:
    t = np.clip(np.einsum("...j,...j->...", p - a, ab) / np.einsum("...j,...j->...", ab, ab), 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - p, axis=-1)


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance [m] from each of ``points`` (M, 2) to the closed ``polyline`` (N, 2).

    Exact: the nearest vertex bounds the distance from above (U), and a segment of length ℓ is
    nowhere nearer than (its nearer end − ℓ/2), so only segments with an end within U + ℓ_max/2
    of the point are measured.
    """
    a = np.asarray(polyline, dtype=float)
    points = np.asarray(points, dtype=float)
    ab = np.roll(a, -1, axis=0) - a
    half = 0.5 * float(np.max(np.linalg.norm(ab, axis=1)))
    tree = cKDTree(a)
    k = min(len(a), 16)
    near_d, near = tree.query(points, k=k)
    near_d, near = near_d.reshape(len(points), k), near.reshape(len(points), k)
    reach = near_d[:, 0] + half + 1e-12  # every vertex that can matter lies within this
    segs = np.concatenate([near, (near - 1) % len(a)], axis=1)
    out = np.min(_point_segment_distance(points[:, None, :], a[segs], ab[segs]), axis=1)
    crowded = np.flatnonzero((near_d[:, -1] <= reach) & (k < len(a)))  # more vertices within reach than k
    if crowded.size:  # every segment that ends at a vertex within reach, for all these points at once
        within = tree.query_ball_point(points[crowded], reach[crowded])
        vertex = np.concatenate([np.asarray(w, dtype=np.int64) for w in within])
        owner = np.repeat(np.arange(crowded.size), [len(w) for w in within])
        owner, seg = np.concatenate([owner, owner]), np.concatenate([vertex, (vertex - 1) % len(a)])
        nearest = np.full(crowded.size, np.inf)
        np.minimum.at(nearest, owner, _point_segment_distance(points[crowded][owner], a[seg], ab[seg]))
        out[crowded] = nearest
    return out


def branch_gap(points: np.ndarray, separation: float) -> float:
    """Smallest distance [m] between samples of a closed, uniformly sampled curve lying more than
    ``separation`` [m] apart along it."""
    pts = np.asarray(points, dtype=float)
    n = len(pts)
    length = float(np.sum(np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)))
    tree = cKDTree(pts)
    radius = separation
    while True:  # grow the search radius until a pair far apart along the curve is found within it
        pairs = tree.query_pairs(radius, output_type="ndarray")
        if pairs.size:
            along = np.abs(pairs[:, 0] - pairs[:, 1]) * (length / n)
            along = np.minimum(along, length - along)
            far = pairs[along > separation]
            if far.size:
                return float(np.min(np.linalg.norm(pts[far[:, 0]] - pts[far[:, 1]], axis=1)))
        if radius > 2.0 * length:
            raise ValueError("no two samples lie that far apart along the curve")
        radius *= 2.0


def reference_curve(
    angles: GaitAngles, l1: float, l2: float, reg: Regularization | None
) -> tuple[np.ndarray, np.ndarray, RegularizationReport | None]:
    """Foot curve (uniform in arc length, ``ARC_SAMPLES`` points) and its gait phase, regularized or raw."""
    phase = np.arange(DENSE_SAMPLES) / DENSE_SAMPLES
    thigh, knee = periodic_angles(angles, phase)
    raw = foot_curve(l1, l2, thigh, knee)
    if reg is None:
        pts, ph, _ = resample_by_arc_length(raw, phase, ARC_SAMPLES)
        return pts, ph, None
    floored = foot_curve(l1, l2, thigh, soft_floor(knee, reg.knee_floor, reg.knee_floor_softness))
    pts, ph, width = smooth_to_curvature(floored, phase, reg)
    return pts, ph, regularization_report(raw, knee, pts, l1, l2, width)


def regularization_report(
    raw: np.ndarray, raw_knee: np.ndarray, pts: np.ndarray, l1: float, l2: float, width: float
) -> RegularizationReport:
    """What a regularization did: the raw curve (dense, in gait order) and its knee [rad] against the reference
    ``pts`` (uniform in arc length), for a leg l1, l2 [m]; ``width`` is the smoothing's [m]."""
    raw_pts, _, raw_len = resample_by_arc_length(raw, np.arange(len(raw)) / len(raw), ARC_SAMPLES)
    return RegularizationReport(
        min_knee_raw=float(np.min(raw_knee)),
        min_knee=float(np.min(inverse_kinematics(l1, l2, pts)[:, 1])),
        smoothing_width=width,
        max_curvature_raw=float(np.max(np.abs(spectral_curvature(raw_pts, raw_len)))),
        max_deviation_from_raw=float(np.max(distance_to_polyline(pts, raw))),
        min_reach_margin=float(np.min(l1 + l2 - np.linalg.norm(pts, axis=1))),
        min_branch_gap=branch_gap(pts, BRANCH_SEPARATION),
    )
