"""What the 3D scene draws, as plain arrays: the leg, the path, the tunnel, the force arrows, the trace.

No viser here, so each piece is tested directly. The sagittal plane of frame 0 (x forward, y up,
``exoffc_core.conventions``) is drawn as the world's x–z plane (viser's up is +z): a planar point
(x, y) sits at (x, 0, y), and a camera on −y looking along +y sees walking go to the right.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.kinematics import foot_position, inverse_kinematics, knee_position

FORCE_SCALE_N_PER_M = 2000.0
"""Arrow length: 20 N per cm of arrow (2000 N per m)."""
MIN_ARROW_FORCE = 1.0
"""[N] arrows for smaller forces are hidden (a zero-length arrow would still draw its head)."""


def to_world(xy: np.ndarray) -> np.ndarray:
    """Planar frame-0 points [m], shape (..., 2) → world points, shape (..., 3) (y becomes z)."""
    xy = np.asarray(xy, dtype=float)
    out = np.zeros((*xy.shape[:-1], 3))
    out[..., 0] = xy[..., 0]
    out[..., 2] = xy[..., 1]
    return out


def leg_points(l1: float, l2: float, q: np.ndarray) -> np.ndarray:
    """Hip, knee and foot in frame 0 [m], shape (3, 2)."""
    return np.array([[0.0, 0.0], knee_position(l1, q), foot_position(l1, l2, q)])


def segment_pose(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Centre (world, (3,)), length [m] and the wxyz quaternion turning a cylinder's +z axis onto a→b
    (planar points)."""
    a3, b3 = to_world(a), to_world(b)
    v = b3 - a3
    length = float(np.linalg.norm(v))
    # A rotation about world y by the angle from +z to v (v lies in the x–z plane).
    angle = float(np.arctan2(v[0], v[2]))
    wxyz = np.array([np.cos(angle / 2), 0.0, np.sin(angle / 2), 0.0])
    return 0.5 * (a3 + b3), length, wxyz


@dataclasses.dataclass(frozen=True)
class PathDrawing:
    """The desired path sampled for drawing, with its unit normals and how far each side reaches (frame 0)."""

    points: np.ndarray
    """Path points [m], shape (N, 2) (closed: the last joins the first)."""
    normals: np.ndarray
    """Unit normals n̂ at those points, shape (N, 2)."""
    reach: np.ndarray
    """[m], shape (N, 2): how far along +n̂ (inside the loop) and −n̂ a point still projects back onto this
    path point. Past it (beyond the centre of a turn tighter than D_t, or nearer another stretch of the
    path) the nearest path point is another one, so the region |d| ≤ D_t ends there."""

    @classmethod
    def of(cls, path: GaitPath, max_turn: float = math.radians(3.0), max_step: float = 0.02,
           max_reach: float = 0.5) -> PathDrawing:  # fmt: skip
        """Samples placed by need: the path turns by at most ``max_turn`` [rad] and runs at most ``max_step``
        [m] between two of them. The default path (1.42 m, |κ| up to 49 1/m at heel strike, 6.9 rad of
        turning) takes about 190 points: finer in the turns than 400 uniform ones (10° a segment there),
        and the browser draws every line of the path and tunnel as a few triangles per segment, which
        cost a software-rendering page most of its frame."""
        s = drawing_samples(path, max_turn, max_step)
        pts, nrm = [], []
        for si in s:
            pr = path.project(path.point(si))
            pts.append(pr.point)
            nrm.append(pr.n)
        points, normals = np.array(pts), np.array(nrm)
        reach = np.array(
            [[_reach(path, p, sign * nv, max_reach) for sign in (1.0, -1.0)] for p, nv in zip(points, normals)]
        )
        return cls(points, normals, reach)


def drawing_samples(path: GaitPath, max_turn: float, max_step: float, resolution: int = 4096) -> np.ndarray:
    """Arc lengths σ_i [m] of the fewest evenly weighted samples with ∫|κ| dσ ≤ ``max_turn`` and Δσ ≤
    ``max_step`` between neighbours: σ_i equally spaced in W(σ) = ∫ max(|κ|/max_turn, 1/max_step) dσ,
    with κ sampled at ``resolution`` points (σ_0 = 0)."""
    s = np.linspace(0.0, path.length, resolution + 1)
    need = np.maximum(np.abs([path.curvature(x) for x in s]) / max_turn, 1.0 / max_step)
    weight = np.concatenate([[0.0], np.cumsum(0.5 * (need[1:] + need[:-1]) * np.diff(s))])
    n = max(3, math.ceil(weight[-1]))
    return np.interp(np.arange(n) * (weight[-1] / n), weight, s)


def _reach(path: GaitPath, point: np.ndarray, direction: np.ndarray, limit: float, tol: float = 2e-4) -> float:
    """The largest r ≤ ``limit`` with |d(point + r·direction)| = r (to ``tol``), by bisection [m]."""

    def ok(r: float) -> bool:
        return abs(abs(path.project(point + r * direction).d) - r) <= tol

    if ok(limit):
        return limit
    lo, hi = 0.0, limit
    for _ in range(13):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def tunnel_walls(drawing: PathDrawing, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """The two walls of the region |d| ≤ D_t, each shape (N, 2) [m]: (inner, d = +D_t; outer, d = −D_t).

    Each wall point is offset by D_t along ±n̂, or less where that side of the path reaches less far
    (``PathDrawing.reach``): there the wall is where the region ends.
    """
    inner = np.minimum(half_width, drawing.reach[:, 0])[:, None]
    outer = np.minimum(half_width, drawing.reach[:, 1])[:, None]
    return drawing.points + inner * drawing.normals, drawing.points - outer * drawing.normals


def tunnel_band(drawing: PathDrawing, half_width: float, lift: float = -0.002) -> tuple[np.ndarray, np.ndarray]:
    """A closed strip between the walls: vertices (2N, 3) world [m] and faces (2N, 3).

    ``lift`` shifts the band along world y, just behind the path and the leg, so they draw over it.
    """
    inner, outer = tunnel_walls(drawing, half_width)
    n = len(inner)
    vertices = np.empty((2 * n, 3))
    vertices[0::2] = to_world(inner)
    vertices[1::2] = to_world(outer)
    vertices[:, 1] = lift
    faces = []
    for i in range(n):
        a, b, c, d = 2 * i, 2 * i + 1, (2 * i + 2) % (2 * n), (2 * i + 3) % (2 * n)
        faces += [(a, b, c), (b, d, c)]
    return vertices.astype(np.float32), np.array(faces, dtype=np.uint32)


def polyline_segments(points: np.ndarray, closed: bool) -> np.ndarray:
    """Planar polyline → world line segments, shape (M, 2, 3)."""
    p = to_world(points)
    q = np.roll(p, -1, axis=0) if closed else p[1:]
    p = p if closed else p[:-1]
    return np.stack([p, q], axis=1)


@dataclasses.dataclass(frozen=True)
class Arrows:
    """Force arrows at the foot: world segments (start, end), shape (k, 2, 3), colours (k, 3) and names."""

    points: np.ndarray
    colors: np.ndarray
    names: tuple[str, ...]


ARROW_COLORS = {"F_t": (30, 120, 255), "F_n": (255, 140, 0), "F": (200, 0, 160)}
"""Tangential push blue, normal pull orange, total task force magenta."""
ARROW_LEGEND = (
    f"Arrows at the foot: **F_t** blue, **F_n** orange, total **F** magenta; "
    f"{FORCE_SCALE_N_PER_M / 100:.0f} N per cm, hidden below {MIN_ARROW_FORCE:.0f} N. Grey ghost: the desired pose now."
)


def force_arrows(
    foot: np.ndarray, t_hat: np.ndarray, n_hat: np.ndarray, F_field: np.ndarray, F_total_task: np.ndarray,
    scale: float = FORCE_SCALE_N_PER_M, min_force: float = MIN_ARROW_FORCE,
) -> Arrows:  # fmt: skip
    """Arrows for F_t (along t̂), F_n (along n̂) and the total task force F, in frame 0, from the foot.

    Args:
        foot: Foot P [m], shape (2,).
        t_hat, n_hat: Path frame at P_d, shape (2,) each.
        F_field: Field force (F_t, F_n) in O_p [N], shape (2,).
        F_total_task: Total task force Y â + F_total in O_p [N], shape (2,).
        scale: [N per m] of arrow.
        min_force: [N] smaller forces get no arrow.
    """
    vectors = {
        "F_t": F_field[0] * t_hat,
        "F_n": F_field[1] * n_hat,
        "F": F_total_task[0] * t_hat + F_total_task[1] * n_hat,
    }
    pts, cols, names = [], [], []
    for name, f in vectors.items():
        if np.all(np.isfinite(f)) and np.linalg.norm(f) >= min_force:
            pts.append(np.stack([to_world(foot), to_world(foot + f / scale)]))
            cols.append(ARROW_COLORS[name])
            names.append(name)
    if not pts:
        return Arrows(np.zeros((0, 2, 3)), np.zeros((0, 3), dtype=np.uint8), ())
    return Arrows(np.array(pts), np.array(cols, dtype=np.uint8), tuple(names))


def fading_trace(points: np.ndarray, color=(20, 20, 20), background=(235, 235, 235)) -> tuple[np.ndarray, np.ndarray]:
    """Line segments through the foot's recent points (oldest first), fading from ``background`` to ``color``.

    Returns segments (k, 2, 3) and per-vertex colours (k, 2, 3) uint8.
    """
    points = np.asarray(points, dtype=float)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < 2:
        return np.zeros((0, 2, 3)), np.zeros((0, 2, 3), dtype=np.uint8)
    seg = polyline_segments(points, closed=False)
    w = np.linspace(0.0, 1.0, len(points))
    c = (1 - w)[:, None] * np.asarray(background) + w[:, None] * np.asarray(color)
    cols = np.stack([c[:-1], c[1:]], axis=1).round().astype(np.uint8)
    return seg, cols


def desired_pose(path: GaitPath, phase: float) -> np.ndarray:
    """The joint angles (q1, q2) [rad] that put the foot on the path at gait phase ``phase`` in [0, 1)."""
    return inverse_kinematics(path.l1, path.l2, path.point(path.s_at_phase(phase % 1.0)))
