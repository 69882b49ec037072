"""The whole-step reference (regularization version 2, issue 15 items 2 and 3): the normative knots kept, the knee
floor applied along the foot's ray from the hip, one heel-strike turn with the stretches kept apart."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoffc_core.errors import InvalidParameter
from exoffc_core.model import gait_data
from exoffc_core.model.gait_data import FOOT_OFF, SPEED_GROUPS
from exoffc_core.model.gait_path import WHOLE_STEP, GaitPath
from exoffc_core.model.kinematics import foot_position, inverse_kinematics
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.model.path_geometry import (
    branch_gap,
    distance_to_polyline,
    foot_curve,
    gaussian_smooth_periodic,
    segments_cross,
)
from exoffc_core.model.whole_step import WholeStep, floor_in_task_space, reach
from exoffc_core.presets.schema import path_hash

L1, L2 = 0.494, 0.405


@pytest.fixture(scope="module")
def paths() -> dict[str, GaitPath]:
    return {g: GaitPath.normative(L1, L2, g, regularization=WHOLE_STEP) for g in SPEED_GROUPS}


def knot_distances(path: GaitPath, group: str) -> tuple[np.ndarray, np.ndarray]:
    """Gait phase of each normative knot (thigh = hip flexion − pelvic tilt) and its distance to the path [m]."""
    angles = gait_data.normative_angles(group)
    knots = foot_curve(L1, L2, angles.thigh, angles.knee)
    return angles.phase, distance_to_polyline(knots, path.sample(4096))


@pytest.mark.parametrize("group", SPEED_GROUPS)
def test_every_group_keeps_its_heel_strike_and_stance_within_10_mm_and_late_swing_within_20(paths, group):
    phase, dist = knot_distances(paths[group], group)
    stance = phase < FOOT_OFF[group]
    assert dist[0] <= 0.010, dist[0]  # initial contact: the heel-strike tip
    assert np.max(dist[stance]) <= 0.010, dist[stance]
    assert np.max(dist[~stance]) <= 0.020, dist[~stance]


def test_the_rounded_reference_fails_the_same_measure():
    """Negative control: the version-1 reference pulls the heel-strike tip back ~5 cm (20 of 50 knots over 10 mm)."""
    phase, dist = knot_distances(GaitPath.normative(L1, L2), "Free")
    assert dist[0] > 0.040
    assert np.sum(dist > 0.010) >= 15


@pytest.mark.parametrize("group", SPEED_GROUPS)
def test_one_simple_loop_with_its_stretches_apart_and_the_turn_within_its_curvature(paths, group):
    path = paths[group]
    pts = path.sample(2048)
    assert not segments_cross(pts)
    assert branch_gap(pts, 0.10) >= WHOLE_STEP.min_branch_gap
    assert path.report is not None and path.report.min_branch_gap >= WHOLE_STEP.min_branch_gap
    kappa = np.array([path.curvature(s) for s in np.linspace(0.0, path.length, 4096, endpoint=False)])
    assert np.max(np.abs(kappa)) <= WHOLE_STEP.tip_curvature
    # The turn is tight (the rounded reference's |κ| ≤ 50 1/m would need a turn ~4 times as wide).
    assert np.max(np.abs(kappa)) > 100.0


@pytest.mark.parametrize("group", SPEED_GROUPS)
def test_the_knee_floor_holds_in_task_space(paths, group):
    path = paths[group]
    q = inverse_kinematics(L1, L2, path.sample(2048))
    assert np.min(q[:, 1]) >= WHOLE_STEP.knee_floor - 1e-6
    assert path.report is not None and path.report.min_knee_raw < math.radians(8.0)  # the data go below the floor
    radius = reach(L1, L2, WHOLE_STEP.knee_floor)
    assert np.max(np.linalg.norm(path.sample(2048), axis=1)) <= radius + 1e-6


def test_reach_is_the_distance_from_hip_to_foot():
    rng = np.random.default_rng(3)
    for q1, q2 in rng.uniform([0.0, 0.0], [2 * np.pi, np.pi], size=(50, 2)):
        foot = foot_position(L1, L2, np.array([q1, q2]))
        assert reach(L1, L2, q2) == pytest.approx(float(np.linalg.norm(foot)), rel=1e-12)


def test_the_task_space_floor_moves_points_along_their_ray_only_where_they_reach_too_far():
    rng = np.random.default_rng(5)
    angle = rng.uniform(0.0, 2 * np.pi, 400)
    rho = rng.uniform(0.5, 0.9, 400)
    pts = np.stack([rho * np.sin(angle), rho * np.cos(angle)], axis=1)
    radius, softness = 0.85, 0.0026
    out = floor_in_task_space(pts, radius, softness)
    out_rho = np.linalg.norm(out, axis=1)
    assert np.allclose(pts[:, 0] * out[:, 1] - pts[:, 1] * out[:, 0], 0.0, atol=1e-15)  # the same ray
    assert np.all(np.einsum("ij,ij->i", pts, out) > 0.0)  # the same side of the hip
    assert np.all(out_rho <= np.minimum(rho, radius) + 1e-15)
    inside, outside = rho < radius - 10 * softness, rho > radius + 10 * softness
    assert np.allclose(out_rho[inside], rho[inside], atol=softness / 20)
    assert np.allclose(out_rho[outside], radius, atol=softness / 20)


def test_local_smoothing_equals_the_uniform_one_when_every_width_is_the_same():
    rng = np.random.default_rng(9)
    values, spacing = rng.normal(size=512), 0.002
    uniform = gaussian_smooth_periodic(values, spacing, 0.01)
    local = gaussian_smooth_periodic(values, spacing, np.full(512, 0.01))
    assert np.max(np.abs(uniform - local)) < 1e-9
    assert np.array_equal(gaussian_smooth_periodic(values, spacing, np.zeros(512)), values)  # zero width: unchanged


def test_the_choice_names_its_reference_and_the_default_is_the_version_1_path():
    rounded, whole = PathChoice(), PathChoice(reference="whole_step")
    assert path_hash(build_path(rounded, L1, L2)) == path_hash(GaitPath.normative(L1, L2))
    assert path_hash(build_path(whole, L1, L2)) == path_hash(GaitPath.normative(L1, L2, regularization=WHOLE_STEP))
    assert path_hash(build_path(whole, L1, L2)) != path_hash(build_path(rounded, L1, L2))
    assert rounded.path_id == "normative:Free:thigh_vs_vertical:x1"  # as before the field existed
    assert whole.path_id == "normative:Free:thigh_vs_vertical:x1:whole_step"
    assert PathChoice.model_validate({"speed_group": "Slow"}).reference == "rounded"
    with pytest.raises(ValueError):
        PathChoice(reference="smooth")  # type: ignore[arg-type]  # refused: not a reference


def test_settings_are_checked():
    for bad in (
        {"knee_floor": math.radians(1.0)},
        {"floor_softness": 0.0},
        {"tip_curvature": 5.0},
        {"tip_spread": 0.0},
        {"min_branch_gap": -0.001},
        {"profile_smoothing": 0.3},
    ):
        with pytest.raises(InvalidParameter):
            WholeStep(**bad)
