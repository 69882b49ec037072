"""What the 3D scene draws (``exoffc_app.views.geometry``): checked against kinematics, the path's own projection
and plain vector algebra, never against the function under test.

The sagittal plane of frame 0 (x forward, y up) is the world's x–z plane: (x, y) → (x, 0, y).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoffc_app.views.geometry import (
    ARROW_COLORS,
    FORCE_SCALE_N_PER_M,
    MIN_ARROW_FORCE,
    PathDrawing,
    desired_pose,
    fading_trace,
    force_arrows,
    leg_points,
    polyline_segments,
    segment_pose,
    to_world,
    tunnel_band,
    tunnel_walls,
)
from exoffc_core.conventions import direction, normal_from_tangent
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.kinematics import foot_position, knee_position

L1, L2 = 0.494, 0.405
"""Table 1 thigh and shank lengths [m]."""


@pytest.fixture(scope="module")
def drawing(path: GaitPath) -> PathDrawing:
    return PathDrawing.of(path)


def rotate(wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v rotated by the unit quaternion (w, x, y, z): v + 2w (u × v) + 2 u × (u × v), u = (x, y, z)."""
    w, u = wxyz[0], np.asarray(wxyz[1:])
    uv = np.cross(u, v)
    return v + 2.0 * w * uv + 2.0 * np.cross(u, uv)


# -- frames -------------------------------------------------------------------------------------
def test_to_world_puts_the_sagittal_plane_in_the_world_xz_plane() -> None:
    """(x, y) → (x, 0, y) for any leading shape."""
    np.testing.assert_array_equal(to_world(np.array([0.3, -0.8])), [0.3, 0.0, -0.8])
    rng = np.random.default_rng(1)
    xy = rng.normal(size=(4, 5, 2))
    w = to_world(xy)
    assert w.shape == (4, 5, 3)
    np.testing.assert_array_equal(w[..., 0], xy[..., 0])
    np.testing.assert_array_equal(w[..., 1], 0.0)
    np.testing.assert_array_equal(w[..., 2], xy[..., 1])


def test_leg_points_are_hip_knee_foot_of_the_kinematics() -> None:
    """Hip at the origin, knee and foot from ``kinematics``; the segments have lengths l1 and l2."""
    rng = np.random.default_rng(2)
    for q in [np.array([math.pi, 0.0]), np.array([math.radians(170), math.radians(25)]), *rng.uniform(-4, 4, (20, 2))]:
        hip, knee, foot = leg_points(L1, L2, q)
        np.testing.assert_array_equal(hip, [0.0, 0.0])
        np.testing.assert_allclose(knee, knee_position(L1, q), atol=1e-15)
        np.testing.assert_allclose(foot, foot_position(L1, L2, q), atol=1e-15)
        assert np.linalg.norm(knee - hip) == pytest.approx(L1, abs=1e-12)
        assert np.linalg.norm(foot - knee) == pytest.approx(L2, abs=1e-12)


def test_leg_hanging_straight_down_has_the_foot_at_minus_l1_plus_l2() -> None:
    """q = (π, 0): the leg hangs along −y (conventions: q1 from the upward vertical)."""
    _, knee, foot = leg_points(L1, L2, np.array([math.pi, 0.0]))
    np.testing.assert_allclose(knee, [0.0, -L1], atol=1e-12)
    np.testing.assert_allclose(foot, [0.0, -(L1 + L2)], atol=1e-12)


def test_segment_pose_turns_the_cylinder_axis_onto_a_to_b() -> None:
    """The quaternion turns +z onto (b − a)/|b − a| (world); the centre is the midpoint, the length |b − a|."""
    rng = np.random.default_rng(3)
    pairs = [(np.array([0.0, 0.0]), np.array([0.0, 1.0])),  # straight up: identity
             (np.array([0.0, 0.0]), np.array([0.0, -1.0])),  # straight down: half turn
             (np.array([0.1, 0.2]), np.array([0.5, 0.2])),  # forward
             (np.array([0.1, 0.2]), np.array([-0.5, 0.2]))]  # backward  # fmt: skip
    pairs += [(rng.normal(size=2), rng.normal(size=2)) for _ in range(30)]
    for a, b in pairs:
        centre, length, wxyz = segment_pose(a, b)
        assert np.linalg.norm(wxyz) == pytest.approx(1.0, abs=1e-12)
        v = to_world(b) - to_world(a)
        assert length == pytest.approx(np.linalg.norm(v), abs=1e-12)
        np.testing.assert_allclose(centre, 0.5 * (to_world(a) + to_world(b)), atol=1e-12)
        axis = rotate(wxyz, np.array([0.0, 0.0, 1.0]))
        np.testing.assert_allclose(axis, v / np.linalg.norm(v), atol=1e-12)
        # The cylinder's ends, centre ± (length/2)·axis, are the two joints.
        np.testing.assert_allclose(centre - 0.5 * length * axis, to_world(a), atol=1e-12)
        np.testing.assert_allclose(centre + 0.5 * length * axis, to_world(b), atol=1e-12)


def test_thigh_and_shank_poses_reach_the_knee_and_the_foot() -> None:
    """The scene's use: segment_pose of leg_points puts each cylinder's far end on the next joint."""
    q = np.array([math.radians(160), math.radians(40)])
    hip, knee, foot = leg_points(L1, L2, q)
    for (a, b), expected_length in (((hip, knee), L1), ((knee, foot), L2)):
        centre, length, wxyz = segment_pose(a, b)
        assert length == pytest.approx(expected_length, abs=1e-12)
        tip = centre + 0.5 * length * rotate(wxyz, np.array([0.0, 0.0, 1.0]))
        np.testing.assert_allclose(tip, to_world(b), atol=1e-12)


# -- path and tunnel ----------------------------------------------------------------------------
def test_path_drawing_lies_on_the_path_with_unit_normals(path: GaitPath, drawing: PathDrawing) -> None:
    """Each drawn point is on the path (d = 0), each normal unit and n̂ = (t_y, −t_x) of the projection."""
    assert drawing.points.shape == drawing.normals.shape == (len(drawing.points), 2)
    np.testing.assert_allclose(np.linalg.norm(drawing.normals, axis=1), 1.0, atol=1e-12)
    for p, n in zip(drawing.points[::7], drawing.normals[::7]):
        pr = path.project(p)
        assert abs(pr.d) < 1e-9
        np.testing.assert_allclose(n, normal_from_tangent(pr.t), atol=1e-9)


@pytest.mark.parametrize(("max_turn_deg", "max_step"), [(3.0, 0.02), (1.0, 0.05), (10.0, 0.005)])
def test_path_drawing_turns_and_steps_no_more_than_asked_with_few_points(
    path: GaitPath, max_turn_deg: float, max_step: float
) -> None:
    """Between neighbouring drawn points (the last to the first too) the tangent turns by at most
    ``max_turn`` and the chord is at most ``max_step`` (1 % slack for the κ grid), and the count is within
    2 % of the fewest that can: ∫|κ| dσ / max_turn + L / max_step bounds it from above, their max from below."""
    drawing = PathDrawing.of(path, max_turn=math.radians(max_turn_deg), max_step=max_step)
    n = len(drawing.points)
    heading = np.arctan2(-drawing.normals[:, 0], drawing.normals[:, 1])  # n̂ = (t_y, −t_x)
    turn = np.abs((np.roll(heading, -1) - heading + np.pi) % (2 * np.pi) - np.pi)
    chord = np.linalg.norm(np.roll(drawing.points, -1, axis=0) - drawing.points, axis=1)
    assert turn.max() <= 1.01 * math.radians(max_turn_deg) and chord.max() <= 1.01 * max_step
    s = np.linspace(0.0, path.length, 20_001)
    total_turn = float(np.sum(np.abs([path.curvature(x) for x in s[:-1]])) * (s[1] - s[0]))
    by_turn, by_step = total_turn / math.radians(max_turn_deg), path.length / max_step
    assert 0.98 * max(by_turn, by_step) <= n <= 1.02 * (by_turn + by_step), (n, by_turn, by_step)


@pytest.mark.parametrize("half_width", [0.005, 0.01, 0.02])
def test_tunnel_walls_are_at_signed_distance_plus_and_minus_d_t(
    path: GaitPath, drawing: PathDrawing, half_width: float
) -> None:
    """Inner wall at d = +D_t, outer at d = −D_t (d from the path's own global projection).

    D_t up to 2 cm: the regularized path's tightest turn has a radius of 2.03 cm, so a wider
    inner wall would run past its centre of curvature (trimmed there: see the test below).
    """
    inner, outer = tunnel_walls(drawing, half_width)
    assert inner.shape == outer.shape == drawing.points.shape
    for p in inner:
        assert path.project(p).d == pytest.approx(half_width, abs=1e-6)
    for p in outer:
        assert path.project(p).d == pytest.approx(-half_width, abs=1e-6)


@pytest.mark.parametrize("half_width", [0.005, 0.01, 0.02])
def test_tunnel_band_vertices_alternate_inner_outer_at_distance_d_t(
    path: GaitPath, drawing: PathDrawing, half_width: float
) -> None:
    """Band vertex 2i on the inner wall (d = +D_t), 2i+1 on the outer (d = −D_t), in the x–z plane; y = lift."""
    lift = -0.002
    vertices, _ = tunnel_band(drawing, half_width, lift=lift)
    n = len(drawing.points)
    assert vertices.shape == (2 * n, 3)
    np.testing.assert_allclose(vertices[:, 1], lift, atol=1e-9)
    for k, v in enumerate(vertices.astype(float)):
        pr = path.project(np.array([v[0], v[2]]))
        expected = half_width if k % 2 == 0 else -half_width
        assert pr.d == pytest.approx(expected, abs=1e-6), f"vertex {k}"
        # The rung 2i–2i+1 crosses the path at drawn point i, along its normal.
        ds = (pr.s - path.project(drawing.points[k // 2]).s + 0.5 * path.length) % path.length - 0.5 * path.length
        assert abs(ds) < 1e-4, f"vertex {k}"  # float32 vertices, amplified by 1/(1 − κ d) near the tight turn


def test_tunnel_band_is_a_closed_strip(drawing: PathDrawing) -> None:
    """2N faces over 2N vertices, valid indices, no degenerate triangle, an annulus (closed, two boundary loops).

    Each rung and each diagonal is shared by two triangles, each wall edge belongs to one; the
    Euler characteristic V − E + F of an annulus is 0.
    """
    vertices, faces = tunnel_band(drawing, 0.01)
    n = len(drawing.points)
    assert faces.shape == (2 * n, 3)
    assert faces.min() >= 0 and faces.max() < len(vertices)
    assert all(len(set(f)) == 3 for f in faces.tolist())
    edges: dict[tuple[int, int], int] = {}
    for f in faces.tolist():
        for i in range(3):
            e = tuple(sorted((f[i], f[(i + 1) % 3])))
            edges[e] = edges.get(e, 0) + 1
    assert len(vertices) - len(edges) + len(faces) == 0
    wall = {tuple(sorted((k, (k + 2) % (2 * n)))) for k in range(2 * n)}
    assert wall <= set(edges), "every wall segment, the last joining the first, is an edge"
    for e, count in edges.items():
        assert count == (1 if e in wall else 2), e
    # Every triangle has area (D_t = 1 cm is well inside the smallest radius of curvature).
    v = vertices.astype(float)[:, [0, 2]]
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    area = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    assert area.min() > 1e-8


def test_default_tunnel_walls_bound_the_region_within_d_t(path: GaitPath, drawing: PathDrawing) -> None:
    """At the default D_t (5 cm) the walls are where |d| = D_t, or where the region ends before that.

    The tightest turn has a 2 cm radius: inside it, points farther than its centre project onto
    another part of the path, so the inner wall stops at the centre (``PathDrawing.reach``)
    instead of crossing the loop.
    """
    inner, outer = tunnel_walls(drawing, 0.05)
    d_in = np.array([path.project(p).d for p in inner])
    d_out = np.array([path.project(p).d for p in outer])
    np.testing.assert_allclose(d_in, np.minimum(0.05, drawing.reach[:, 0]), atol=3e-4)
    np.testing.assert_allclose(d_out, -np.minimum(0.05, drawing.reach[:, 1]), atol=3e-4)
    trimmed = drawing.reach[:, 0] < 0.05
    assert 0 < trimmed.sum() < len(trimmed), "the inside of the tight turns is trimmed, the rest is not"
    assert d_in.min() > 0.015, "the inner wall never comes near the path (no crossing of the loop)"
    np.testing.assert_allclose(d_in[~trimmed], 0.05, atol=3e-4)


def test_polyline_segments_closed_and_open() -> None:
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    closed = polyline_segments(pts, closed=True)
    assert closed.shape == (3, 2, 3)
    np.testing.assert_array_equal(closed[-1], [[1.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    opened = polyline_segments(pts, closed=False)
    assert opened.shape == (2, 2, 3)
    np.testing.assert_array_equal(opened[:, 0], to_world(pts[:-1]))
    np.testing.assert_array_equal(opened[:, 1], to_world(pts[1:]))


# -- force arrows -------------------------------------------------------------------------------
def _frame(angle: float) -> tuple[np.ndarray, np.ndarray]:
    t = direction(angle)
    return t, normal_from_tangent(t)


def test_force_arrows_point_along_the_path_frame_with_the_scale() -> None:
    """F_t along t̂, F_n along n̂, F = F_t t̂ + F_n n̂ of the task force; arrow length |F| / (2000 N/m)."""
    foot = np.array([0.12, -0.85])
    t_hat, n_hat = _frame(math.radians(100.0))
    F_field, F_task = np.array([30.0, -12.0]), np.array([25.0, 40.0])
    arrows = force_arrows(foot, t_hat, n_hat, F_field, F_task)
    assert arrows.names == ("F_t", "F_n", "F")
    expected = {"F_t": 30.0 * t_hat, "F_n": -12.0 * n_hat, "F": 25.0 * t_hat + 40.0 * n_hat}
    for i, name in enumerate(arrows.names):
        start, end = arrows.points[i]
        np.testing.assert_allclose(start, to_world(foot), atol=1e-15)
        np.testing.assert_allclose(end - start, to_world(expected[name]) / FORCE_SCALE_N_PER_M, atol=1e-12)
        assert np.linalg.norm(end - start) == pytest.approx(np.linalg.norm(expected[name]) / 2000.0, rel=1e-12)
        np.testing.assert_array_equal(arrows.colors[i], ARROW_COLORS[name])
    # F_n pulls back toward the path: opposite to n̂ for a negative F_n.
    assert np.dot((arrows.points[1, 1] - arrows.points[1, 0])[[0, 2]], n_hat) < 0
    # |F| = √(25² + 40²) N; the total task force arrow.
    assert np.linalg.norm(arrows.points[2, 1] - arrows.points[2, 0]) == pytest.approx(math.hypot(25, 40) / 2000.0)


def test_twenty_newtons_draw_one_centimetre() -> None:
    t_hat, n_hat = _frame(math.radians(90.0))  # t̂ = +x
    arrows = force_arrows(np.zeros(2), t_hat, n_hat, np.array([20.0, 0.0]), np.array([0.0, 0.0]))
    assert arrows.names == ("F_t",)
    np.testing.assert_allclose(arrows.points[0, 1] - arrows.points[0, 0], [0.01, 0.0, 0.0], atol=1e-15)


def test_small_and_nan_forces_get_no_arrow() -> None:
    """Below MIN_ARROW_FORCE (1 N) and NaN (no controller output) arrows are hidden; none left gives empty arrays."""
    t_hat, n_hat = _frame(0.3)
    foot = np.array([0.0, -0.9])
    a = force_arrows(foot, t_hat, n_hat, np.array([0.5 * MIN_ARROW_FORCE, 3.0]), np.array([np.nan, np.nan]))
    assert a.names == ("F_n",)
    assert a.points.shape == (1, 2, 3) and a.colors.shape == (1, 3)
    b = force_arrows(foot, t_hat, n_hat, np.array([np.nan, 0.2]), np.array([0.3, np.nan]))
    assert b.names == () and b.points.shape == (0, 2, 3) and b.colors.shape == (0, 3)
    # Just above the threshold the arrow is drawn, just below it is not.
    c = force_arrows(foot, t_hat, n_hat, np.array([1.01 * MIN_ARROW_FORCE, 0.99 * MIN_ARROW_FORCE]), np.zeros(2))
    assert c.names == ("F_t",)
    # The threshold is on |F|: two 0.8 N components make a 1.13 N total arrow.
    d = force_arrows(foot, t_hat, n_hat, np.zeros(2), np.array([0.8, 0.8]))
    assert d.names == ("F",)


# -- the foot trace -----------------------------------------------------------------------------
def test_fading_trace_goes_from_the_background_to_the_colour_and_drops_nan_rows() -> None:
    color, background = (200, 10, 100), (20, 240, 100)
    pts = np.array([[0.0, 0.0], [0.1, 0.0], [np.nan, np.nan], [0.2, 0.1], [0.3, np.nan], [0.3, 0.2], [0.4, 0.25]])
    seg, cols = fading_trace(pts, color=color, background=background)
    finite = pts[np.all(np.isfinite(pts), axis=1)]
    assert seg.shape == (len(finite) - 1, 2, 3) and cols.shape == seg.shape and cols.dtype == np.uint8
    np.testing.assert_array_equal(seg[:, 0], to_world(finite[:-1]))
    np.testing.assert_array_equal(seg[:, 1], to_world(finite[1:]))
    assert np.all(np.isfinite(seg))
    np.testing.assert_array_equal(cols[0, 0], background)  # oldest
    np.testing.assert_array_equal(cols[-1, 1], color)  # newest
    np.testing.assert_array_equal(cols[1:, 0], cols[:-1, 1])  # one colour per point, shared by its two segments
    per_point = np.vstack([cols[:, 0], cols[-1:, 1]]).astype(int)
    steps = np.diff(per_point, axis=0)
    assert np.all(steps[:, 0] >= 0) and np.all(steps[:, 1] <= 0) and np.all(steps[:, 2] == 0)


def test_fading_trace_needs_two_finite_points() -> None:
    for pts in (np.zeros((0, 2)), np.array([[0.1, 0.2]]), np.array([[0.1, 0.2], [np.nan, 0.0]])):
        seg, cols = fading_trace(pts)
        assert seg.shape == (0, 2, 3) and cols.shape == (0, 2, 3)


# -- the ghost leg ------------------------------------------------------------------------------
def test_desired_pose_puts_the_foot_on_the_path_at_that_phase(path: GaitPath) -> None:
    """foot_position(desired_pose) = C(σ(phase)), the knee flexed; phases wrap modulo 1."""
    for phase in np.linspace(0.0, 1.0, 41, endpoint=False):
        q = desired_pose(path, phase)
        assert q.shape == (2,)
        assert q[1] >= 0.0
        np.testing.assert_allclose(
            foot_position(path.l1, path.l2, q), path.point(path.s_at_phase(phase)), rtol=0, atol=1e-6
        )
    np.testing.assert_allclose(desired_pose(path, 1.25), desired_pose(path, 0.25), atol=1e-12)
    np.testing.assert_allclose(desired_pose(path, -0.25), desired_pose(path, 0.75), atol=1e-12)


def test_desired_pose_foot_is_near_the_path_point_of_that_gait_phase(path: GaitPath) -> None:
    """Against a dense independent inversion of ``gait_phase``: the ghost's foot is within 1.5 mm (one knot) of it."""
    s = np.linspace(0.0, path.length, 20000, endpoint=False)
    ph = np.array([path.gait_phase(v) for v in s])
    for phase in np.linspace(0.0, 1.0, 50, endpoint=False):
        k = int(np.argmin(np.abs((ph - phase + 0.5) % 1.0 - 0.5)))
        foot = foot_position(path.l1, path.l2, desired_pose(path, phase))
        assert np.linalg.norm(foot - path.point(s[k])) < 1.5e-3, phase
