"""Tests of ``exoffc_core.model.kinematics`` and ``exoffc_core.conventions`` against independent formulas.

Expected values are written out here from docs/formulation.md §Conventions (foot position, clockwise
angles from +y, n̂ = t̂ turned clockwise) or obtained by finite differences; the functions under
test are never used to build their own expected values.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoffc_core import conventions
from exoffc_core.model import kinematics

L1, L2 = 0.494, 0.405
"""Table 1 thigh and shank lengths [m]."""

LENGTHS = ((L1, L2), (0.3, 0.55), (0.6, 0.2))


def _foot(l1: float, l2: float, q1: float, q2: float) -> np.ndarray:
    """docs/formulation.md: x = l1 sin q1 + l2 sin(q1+q2), y = l1 cos q1 + l2 cos(q1+q2)."""
    return np.array([l1 * math.sin(q1) + l2 * math.sin(q1 + q2), l1 * math.cos(q1) + l2 * math.cos(q1 + q2)])


def _random_q(seed: int, n: int = 50) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-2 * np.pi, 2 * np.pi, (n, 2))


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angle difference wrapped to (−π, π]."""
    return np.angle(np.exp(1j * np.asarray(angle)))


def _fd_jacobian(l1: float, l2: float, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for k in range(2):
        dq = np.zeros(2)
        dq[k] = eps
        cols.append((kinematics.foot_position(l1, l2, q + dq) - kinematics.foot_position(l1, l2, q - dq)) / (2 * eps))
    return np.column_stack(cols)


# ---------------------------------------------------------------------------------------------
# Foot position, J, J̇
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("l1, l2", LENGTHS)
def test_foot_position_formula(l1, l2):
    for q in _random_q(1):
        np.testing.assert_allclose(kinematics.foot_position(l1, l2, q), _foot(l1, l2, *q), rtol=0, atol=1e-14)


def test_foot_position_landmarks():
    # Hanging straight down.
    np.testing.assert_allclose(kinematics.foot_position(L1, L2, np.array([np.pi, 0.0])), [0.0, -(L1 + L2)], atol=1e-15)
    # Straight up, and horizontal forward (+x at q1 = π/2, clockwise from +y).
    np.testing.assert_allclose(kinematics.foot_position(L1, L2, np.array([0.0, 0.0])), [0.0, L1 + L2], atol=1e-15)
    np.testing.assert_allclose(kinematics.foot_position(L1, L2, np.array([np.pi / 2, 0.0])), [L1 + L2, 0.0], atol=1e-15)
    # Thigh down, knee flexed 90°: the shank points backwards (−x) from the knee.
    np.testing.assert_allclose(kinematics.foot_position(L1, L2, np.array([np.pi, np.pi / 2])), [-L2, -L1], atol=1e-15)


def test_knee_position():
    for q in _random_q(2, n=10):
        np.testing.assert_allclose(kinematics.knee_position(L1, q), _foot(L1, 0.0, *q), atol=1e-15)


@pytest.mark.parametrize("l1, l2", LENGTHS)
def test_jacobian_matches_finite_differences(l1, l2):
    for q in _random_q(3):
        np.testing.assert_allclose(kinematics.jacobian(l1, l2, q), _fd_jacobian(l1, l2, q), rtol=0, atol=1e-8)


@pytest.mark.parametrize("l1, l2", LENGTHS)
def test_jacobian_determinant(l1, l2):
    for q in _random_q(4):
        assert np.linalg.det(kinematics.jacobian(l1, l2, q)) == pytest.approx(-l1 * l2 * math.sin(q[1]), abs=1e-14)


def test_jacobian_singular_with_straight_knee():
    j = kinematics.jacobian(L1, L2, np.array([2.7, 0.0]))
    assert abs(np.linalg.det(j)) < 1e-15
    # Both columns are along the same line (the leg): only motion across the leg is possible.
    assert np.linalg.matrix_rank(j, tol=1e-12) == 1


@pytest.mark.parametrize("l1, l2", LENGTHS)
def test_jacobian_dot_matches_finite_differences(l1, l2):
    rng = np.random.default_rng(5)
    eps = 1e-6
    for q in _random_q(6):
        qd = rng.uniform(-6.0, 6.0, 2)
        fd = (kinematics.jacobian(l1, l2, q + eps * qd) - kinematics.jacobian(l1, l2, q - eps * qd)) / (2 * eps)
        jd = kinematics.jacobian_dot(l1, l2, q, qd)
        np.testing.assert_allclose(jd, fd, rtol=0, atol=1e-7 * (1 + np.abs(qd).max()))


def test_jacobian_dot_gives_foot_acceleration():
    """ẍ = J q̈ + J̇ q̇, checked against the second time difference of the foot along a motion."""
    q0, qd, qdd = np.array([2.9, 0.6]), np.array([1.5, -2.0]), np.array([3.0, 4.0])
    h = 1e-4

    def foot_at(t: float) -> np.ndarray:
        return _foot(L1, L2, *(q0 + qd * t + 0.5 * qdd * t**2))

    acc_fd = (foot_at(h) - 2 * foot_at(0.0) + foot_at(-h)) / h**2
    acc = kinematics.jacobian(L1, L2, q0) @ qdd + kinematics.jacobian_dot(L1, L2, q0, qd) @ qd
    np.testing.assert_allclose(acc, acc_fd, rtol=0, atol=1e-5)


# ---------------------------------------------------------------------------------------------
# Inverse kinematics
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("l1, l2", LENGTHS)
def test_inverse_kinematics_round_trip_vectorized(l1, l2):
    rng = np.random.default_rng(7)
    n = 200
    q = np.column_stack([rng.uniform(-3 * np.pi, 3 * np.pi, n), rng.uniform(0.05, 2.5, n)])
    xy = np.array([_foot(l1, l2, *qi) for qi in q])
    sol = kinematics.inverse_kinematics(l1, l2, xy)
    assert sol.shape == (n, 2)
    np.testing.assert_allclose(sol[:, 1], q[:, 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(_wrap(sol[:, 0] - q[:, 0]), 0.0, rtol=0, atol=1e-9)
    assert np.all((sol[:, 0] >= 0.0) & (sol[:, 0] < 2 * np.pi))


def test_inverse_kinematics_single_point_and_batch_shape():
    q = np.array([np.pi - 0.3, 0.4])
    sol = kinematics.inverse_kinematics(L1, L2, _foot(L1, L2, *q))
    assert sol.shape == (2,)
    np.testing.assert_allclose(sol, q, atol=1e-12)
    batch = np.broadcast_to(_foot(L1, L2, *q), (3, 4, 2))
    sol_b = kinematics.inverse_kinematics(L1, L2, batch)
    assert sol_b.shape == (3, 4, 2)
    np.testing.assert_allclose(sol_b, np.broadcast_to(q, (3, 4, 2)), atol=1e-12)


def test_inverse_kinematics_out_of_reach_straightens_leg_toward_target():
    target = np.array([0.3, -1.5])  # beyond l1 + l2
    sol = kinematics.inverse_kinematics(L1, L2, target)
    assert sol[1] == pytest.approx(0.0, abs=1e-12)
    toward = math.atan2(target[0], target[1])
    assert _wrap(sol[0] - toward) == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# Conventions
# ---------------------------------------------------------------------------------------------


def test_joint_angles_from_clinical():
    hip = np.deg2rad([0.0, 30.0, -10.0])
    knee = np.deg2rad([0.0, 60.0, 5.0])
    q = conventions.joint_angles_from_clinical(hip, knee)
    assert q.shape == (3, 2)
    np.testing.assert_allclose(q[:, 0], np.pi - hip, atol=1e-15)
    np.testing.assert_allclose(q[:, 1], knee, atol=1e-15)
    np.testing.assert_allclose(conventions.joint_angles_from_clinical(0.0, 0.0), [np.pi, 0.0], atol=1e-15)


def test_clinical_flexion_moves_limbs_the_right_way():
    """Hip flexion swings the knee forward (+x); knee flexion swings the foot back behind the knee."""
    q = conventions.joint_angles_from_clinical(np.deg2rad(20.0), np.deg2rad(40.0))
    knee = _foot(L1, 0.0, *q)
    foot = _foot(L1, L2, *q)
    assert knee[0] > 0.0 and knee[1] < 0.0
    shank = foot - knee
    thigh = knee
    # q2 > 0 turns the shank clockwise from the thigh (z-cross product < 0 with x right, y up):
    # with the thigh pointing down and forward, that is down and back.
    cross = thigh[0] * shank[1] - thigh[1] * shank[0]
    assert cross < 0.0
    assert foot[0] < knee[0]


DIRECTIONS = (
    (0.0, (0.0, 1.0)),
    (np.pi / 2, (1.0, 0.0)),
    (np.pi, (0.0, -1.0)),
    (-np.pi / 2, (-1.0, 0.0)),
    (np.pi / 4, (math.sqrt(0.5), math.sqrt(0.5))),
)


@pytest.mark.parametrize("theta, expected", DIRECTIONS)
def test_direction_clockwise_from_up(theta, expected):
    np.testing.assert_allclose(conventions.direction(theta), expected, atol=1e-15)


def test_normal_from_tangent_up_points_right():
    np.testing.assert_allclose(conventions.normal_from_tangent(np.array([0.0, 1.0])), [1.0, 0.0], atol=0)
    np.testing.assert_allclose(conventions.normal_from_tangent(np.array([1.0, 0.0])), [0.0, -1.0], atol=0)


def test_normal_is_tangent_turned_clockwise():
    for theta in np.random.default_rng(8).uniform(-np.pi, np.pi, 50):
        t = np.array([math.sin(theta), math.cos(theta)])
        n = conventions.normal_from_tangent(t)
        # Turned clockwise by 90°: the direction at θ + π/2.
        np.testing.assert_allclose(n, [math.sin(theta + np.pi / 2), math.cos(theta + np.pi / 2)], atol=1e-15)
        assert abs(n @ t) < 1e-15
        assert t[0] * n[1] - t[1] * n[0] == pytest.approx(-1.0, abs=1e-15)  # clockwise turn


def test_rotation_0p_orthogonal_with_tangent_and_normal_columns():
    for theta in np.random.default_rng(9).uniform(-np.pi, np.pi, 50):
        t = np.array([math.sin(theta), math.cos(theta)])
        r = conventions.rotation_0p(t)
        np.testing.assert_allclose(r.T @ r, np.eye(2), atol=1e-15)
        np.testing.assert_allclose(r[:, 0], t, atol=0)
        np.testing.assert_allclose(r[:, 1], [t[1], -t[0]], atol=0)
        # Maps O_p components (tangential, normal) to frame 0.
        v_p = np.array([0.7, -0.2])
        np.testing.assert_allclose(r @ v_p, 0.7 * t - 0.2 * np.array([t[1], -t[0]]), atol=1e-15)


def test_rotation_0p_derivative_is_r_omega():
    """docs/formulation.md: Ṙ = R Ω with Ω = ω [[0, −1], [1, 0]], ω = dθ_t/dt (here ω = 1)."""
    omega = np.array([[0.0, -1.0], [1.0, 0.0]])
    eps = 1e-6
    for theta in np.random.default_rng(10).uniform(-np.pi, np.pi, 20):

        def r_at(a: float) -> np.ndarray:
            return conventions.rotation_0p(np.array([math.sin(a), math.cos(a)]))

        r_dot = (r_at(theta + eps) - r_at(theta - eps)) / (2 * eps)
        np.testing.assert_allclose(r_dot, r_at(theta) @ omega, atol=1e-9)
