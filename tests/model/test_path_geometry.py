"""The geometry helpers behind the reference path, against brute force."""

from __future__ import annotations

import numpy as np

from exoffc_core.model.path_geometry import distance_to_polyline


def brute_force_distance(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """min over every segment of the closed polyline of |p − (a + t (b − a))|, t ∈ [0, 1] (no pruning)."""
    a = polyline
    b = np.roll(polyline, -1, axis=0)
    out = np.empty(len(points))
    for i, p in enumerate(points):
        ab = b - a
        t = np.clip(((p - a) * ab).sum(axis=1) / (ab * ab).sum(axis=1), 0.0, 1.0)
        out[i] = np.min(np.hypot(*(a + t[:, None] * ab - p).T))
    return out


def test_distance_to_a_polyline_is_exact_near_dense_and_far_from_it() -> None:
    """A closed wavy curve of 6000 vertices (segments ~0.2 mm): points on it, 1-30 mm off it (where hundreds
    of vertices lie within the pruning radius, more than the 16 nearest looked at first), and far outside;
    every distance equals the brute force over all 6000 segments."""
    theta = np.linspace(0.0, 2.0 * np.pi, 6000, endpoint=False)
    curve = np.c_[0.3 * np.cos(theta) + 0.01 * np.sin(9 * theta), 0.12 * np.sin(theta)]
    rng = np.random.default_rng(11)
    on = curve[::50]
    normal = np.c_[np.cos(theta[::50]), np.sin(theta[::50])]
    off = on + normal * rng.uniform(-0.03, 0.03, (len(on), 1)) + rng.uniform(0.001, 0.002, (len(on), 1))
    far = rng.uniform(-1.0, 1.0, (50, 2))
    points = np.concatenate([on, off, far])
    got = distance_to_polyline(points, curve)
    np.testing.assert_allclose(got, brute_force_distance(points, curve), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got[: len(on)], 0.0, atol=1e-15)
    assert np.all(got[len(on) : 2 * len(on)] > 0.0)


def test_a_long_segment_near_a_point_counts_though_its_ends_are_farther_than_many_vertices() -> None:
    """A closed polyline of one 2 m segment along y = 0 and a return stretch of 2001 vertices 1 mm apart along
    y = 2 cm: a point 2 mm above the long segment's middle has its 16 nearest vertices all on the return
    stretch (1.8 cm away), yet its distance is 2 mm, to the long segment, whose ends lie 1 m away."""
    back = np.c_[np.linspace(1.0, -1.0, 2001), np.full(2001, 0.02)]
    polyline = np.concatenate([[[-1.0, 0.0], [1.0, 0.0]], back])
    points = np.array([[0.0, 0.002], [0.3, -0.001], [0.0, 0.019], [1.5, 0.0]])
    got = distance_to_polyline(points, polyline)
    np.testing.assert_allclose(got, brute_force_distance(points, polyline), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got[:2], [0.002, 0.001], rtol=1e-9)
