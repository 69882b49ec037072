"""Tests of ``exoffc_core.control.law`` and ``exoffc_core.control.controller``
(docs/formulation.md §Task space, §Control).

Every expected value is built here, independently of the code under test, from the equations
of docs/formulation.md with M, C, G of the leg model (tested on their own in tests/model/test_leg_model.py):

    A_x = J⁻ᵀ M J⁻¹,  H_x = J⁻ᵀ C J⁻¹ − A_x J̇ J⁻¹,  G_x = J⁻ᵀ G,  R = [t̂ n̂],
    A = Rᵀ A_x R,  H_p = Rᵀ H_x R + A Ω,  Ω = ω [[0, −1], [1, 0]],  ω = κ v_t / (1 − κ d),
    G_p = Rᵀ G_x,  Y a = H_p [c, 0] + G_p,  τ = Jᵀ R (Y â + F_total),  â̇ = −P Yᵀ p.

The structural properties are checked numerically: Ȧ − 2H_p skew (Ȧ by central differences
along joint trajectories, R from the projection that follows the foot), and the Lyapunov
function V = ½ pᵀ A p + K_n d^(n+1)/(n+1) (+ ½ ãᵀ P⁻¹ ã with adaptation) non-increasing along
continuous-time closed-loop runs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import NOMINAL_SCALE, AdaptationGains, FieldGains
from exoffc_core.control.law import (
    CONTROL_MODES,
    KNEE_GUARD_DAMPING,
    KNEE_GUARD_STIFFNESS,
    ControlSettings,
    adaptation_rate,
    control_law,
    knee_guard,
    path_regressor,
    project_rate_to_bounds,
    singularity_fade,
)
from exoffc_core.errors import InvalidParameter
from exoffc_core.model import leg_model
from exoffc_core.model.gait_path import GaitPath, PathProjection
from exoffc_core.model.kinematics import inverse_kinematics
from exoffc_core.model.leg_model import LegModel
from exoffc_core.sim.simulation import simulate_continuous, simulate_sampled

L1, L2 = 0.494, 0.405
"""Table 1 thigh and shank lengths [m]."""
ROT = np.array([[0.0, -1.0], [1.0, 0.0]])
"""Ω / ω."""
DEG = math.pi / 180.0
FD_STEP = 1e-6
"""[s] central-difference step for Ȧ (the spline's κ has kinks at knots: the error there is O(h))."""
TIGHT = dict(rtol=1e-9, atol=1e-11, output_rate_hz=1000.0)
"""Solver settings of the Lyapunov runs."""


@pytest.fixture(scope="module")
def path() -> GaitPath:
    return GaitPath.normative(l1=L1, l2=L2)


@pytest.fixture(scope="module")
def raw_path() -> GaitPath:
    return GaitPath.normative(l1=L1, l2=L2, regularization=None)


@pytest.fixture(scope="module")
def leg() -> LegModel:
    return LegModel()


@pytest.fixture(scope="module")
def theta(leg) -> np.ndarray:
    return np.array(leg.theta)


# ---------------------------------------------------------------------------------------------
# Independent helpers (docs/formulation.md, written out)
# ---------------------------------------------------------------------------------------------


def _foot(q: np.ndarray) -> np.ndarray:
    q1, q12 = q[0], q[0] + q[1]
    return np.array([L1 * math.sin(q1) + L2 * math.sin(q12), L1 * math.cos(q1) + L2 * math.cos(q12)])


def _jac(q: np.ndarray) -> np.ndarray:
    c1, s1, c12, s12 = math.cos(q[0]), math.sin(q[0]), math.cos(q[0] + q[1]), math.sin(q[0] + q[1])
    return np.array([[L1 * c1 + L2 * c12, L2 * c12], [-L1 * s1 - L2 * s12, -L2 * s12]])


def _jac_dot(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    c1, s1, c12, s12 = math.cos(q[0]), math.sin(q[0]), math.cos(q[0] + q[1]), math.sin(q[0] + q[1])
    w1, w12 = qd[0], qd[0] + qd[1]
    return np.array(
        [[-L1 * s1 * w1 - L2 * s12 * w12, -L2 * s12 * w12], [-L1 * c1 * w1 - L2 * c12 * w12, -L2 * c12 * w12]]
    )


def _frame(pr: PathProjection) -> np.ndarray:
    return np.column_stack([pr.t, pr.n])


def _omega(pr: PathProjection, q: np.ndarray, qd: np.ndarray) -> float:
    """Turning rate of t̂: ω = κ ṡ, ṡ = v_t / (1 − κ d)."""
    v_t = pr.t @ (_jac(q) @ qd)
    return pr.kappa * v_t / (1.0 - pr.kappa * pr.d)


def _task_dynamics(theta, q, qd, pr, omega):
    """A, H_p, G_p of the path frame (exact form with ω; the paper's form with ω = 0)."""
    Ji = np.linalg.inv(_jac(q))
    M = leg_model.mass_matrix(theta, L1, q)
    C = leg_model.coriolis_matrix(theta, L1, q, qd)
    G = leg_model.gravity_vector(theta, q)
    A_x = Ji.T @ M @ Ji
    H_x = Ji.T @ C @ Ji - A_x @ _jac_dot(q, qd) @ Ji
    R = _frame(pr)
    A = R.T @ A_x @ R
    return A, R.T @ H_x @ R + A @ (omega * ROT), R.T @ (Ji.T @ G)


def _mass_in_frame(theta, q, pr) -> np.ndarray:
    Ji = np.linalg.inv(_jac(q))
    R = _frame(pr)
    return R.T @ Ji.T @ leg_model.mass_matrix(theta, L1, q) @ Ji @ R


def _field(d: float, v_m: np.ndarray, g: FieldGains) -> np.ndarray:
    """Eq. 16–17."""
    phi = 1.0 if abs(d) <= g.tunnel_half_width else 0.0
    kn = 1.0 / g.normal_scale**g.normal_exponent
    f_t = phi * (g.tangential_push - g.tangential_damping * v_m[0])
    return np.array([f_t, -kn * d**g.normal_exponent - g.normal_damping * v_m[1]])


def _package_hp(theta, q, qd, pr, omega) -> np.ndarray:
    """The full H_p as the package's regressor implies it.

    ``path_regressor`` gives H_p [c, 0] for the frame of ``pr``; c = 1 minus c = 0 is the first
    column. For the same frame turned by 90° (t̂' = n̂, n̂' = −t̂, R' = R Q, Q = ROT), which turns at
    the same ω, H_p' = Qᵀ H_p Q, so its first column is Qᵀ H_p e2.
    """
    turned = dataclasses.replace(pr, t=pr.n.copy(), n=-pr.t.copy())
    cols = []
    for frame in (pr, turned):
        y1 = path_regressor(L1, L2, q, qd, frame, 1.0, omega)
        y0 = path_regressor(L1, L2, q, qd, frame, 0.0, omega)
        cols.append((y1 - y0) @ theta)
    return np.column_stack([cols[0], ROT @ cols[1]])


def _sym(X: np.ndarray) -> np.ndarray:
    return 0.5 * (X + X.T)


def _near_path_states(path: GaitPath, rng, n: int, max_offset: float = 0.03, qd_max: float = 3.0):
    """n states (q, q̇, projection): foot at a path point moved along n̂ by up to ±max_offset, q2 > 8°."""
    out = []
    while len(out) < n:
        s0 = rng.uniform(0.0, path.length)
        base = path.project(path.point(s0))
        q = inverse_kinematics(L1, L2, base.point + rng.uniform(-max_offset, max_offset) * base.n)
        if q[1] < 8.0 * DEG:
            continue
        pr = path.project(_foot(q))
        if 1.0 - pr.kappa * pr.d < 0.2:  # near or past the centre of curvature: projection ill-posed
            continue
        out.append((q, rng.uniform(-qd_max, qd_max, 2), pr))
    return out


def _gains(**adaptation) -> FieldGains:
    """The default field with a chosen adaptation law (default: plain Eq. 33 with P = scaled(0.03, 10))."""
    ad = AdaptationGains(**adaptation) if adaptation else AdaptationGains.scaled(0.03, 10.0)
    return FieldGains().replace(adaptation=ad)


def _start(path: GaitPath, s0: float, offset: float, speed: float):
    """q0 with the foot ``offset`` along n̂ from C(s0), q̇0 moving it at ``speed`` along t̂."""
    base = path.project(path.point(s0))
    x = base.point + offset * base.n
    q = inverse_kinematics(L1, L2, x)
    return q, np.linalg.solve(_jac(q), speed * path.project(x).t)


def _lyapunov(res, path: GaitPath, gains: FieldGains, theta, P=None) -> np.ndarray:
    """V = ½ pᵀ A p + K_n d^(n+1)/(n+1) (+ ½ ãᵀ P⁻¹ ã) at each output sample, true parameters."""
    c, n, kn = gains.free_speed, gains.normal_exponent, 1.0 / gains.normal_scale**gains.normal_exponent
    V = np.empty(len(res.t))
    for k in range(len(res.t)):
        q, qd = res.q[k], res.qd[k]
        pr = path.track(_foot(q), res.s[k] % path.length, 0.05)
        A = _mass_in_frame(theta, q, pr)
        p = _frame(pr).T @ (_jac(q) @ qd) - np.array([c, 0.0])
        V[k] = 0.5 * p @ A @ p + kn * pr.d ** (n + 1) / (n + 1)
        if P is not None:
            e = res.a_hat[k] - theta
            V[k] += 0.5 * e @ np.linalg.solve(P, e)
    return V


# ---------------------------------------------------------------------------------------------
# The regressor Y (Eq. 26–27, exact H_p)
# ---------------------------------------------------------------------------------------------


def test_regressor_matches_task_space_dynamics(path, theta):
    rng = np.random.default_rng(20)
    gains = FieldGains()
    c = gains.free_speed
    settings = ControlSettings(path, gains)
    thetas = [theta] + [theta * rng.uniform(-2.0, 2.0, 8) for _ in range(3)]
    curved = 0
    for q, qd, pr in _near_path_states(path, rng, 40):
        om = _omega(pr, q, qd)
        Y = path_regressor(L1, L2, q, qd, pr, c, om)
        out = control_law(q, qd, None, theta, settings)
        assert out.beta == 1.0 and out.projection.s == pytest.approx(pr.s, abs=1e-12)
        np.testing.assert_allclose(out.Y, Y, rtol=1e-12, atol=1e-12 * np.abs(Y).max())
        for th in thetas:
            _, Hp, Gp = _task_dynamics(th, q, qd, pr, om)
            want = Hp @ np.array([c, 0.0]) + Gp
            np.testing.assert_allclose(Y @ th, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
        curved += abs(om) > 5.0
    assert curved >= 5  # the frame term was exercised


def test_regressor_columns_from_linearity(path):
    rng = np.random.default_rng(21)
    c = FieldGains().free_speed
    for q, qd, pr in _near_path_states(path, rng, 30):
        om = _omega(pr, q, qd)
        Y = path_regressor(L1, L2, q, qd, pr, c, om)
        cols = []
        for i in range(8):
            e = np.zeros(8)
            e[i] = 1.0
            _, Hp, Gp = _task_dynamics(e, q, qd, pr, om)
            cols.append(Hp @ np.array([c, 0.0]) + Gp)
        Yc = np.column_stack(cols)
        np.testing.assert_allclose(Y, Yc, rtol=1e-10, atol=1e-10 * np.abs(Yc).max())


def test_paper_form_drops_the_frame_term(path, theta):
    rng = np.random.default_rng(22)
    gains = FieldGains()
    c = gains.free_speed
    paper = ControlSettings(path, gains, exact_frame=False)
    exact = ControlSettings(path, gains, exact_frame=True)
    differs = 0
    for q, qd, pr in _near_path_states(path, rng, 30):
        _, Hp0, Gp = _task_dynamics(theta, q, qd, pr, 0.0)
        want = Hp0 @ np.array([c, 0.0]) + Gp
        got = control_law(q, qd, None, theta, paper).Y @ theta
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
        y_exact = control_law(q, qd, None, theta, exact).Y @ theta
        differs += np.abs(y_exact - got).max() > 1e-3 * np.abs(got).max()
    assert differs >= 5


# ---------------------------------------------------------------------------------------------
# Ȧ − 2H_p is skew (Eq. 22) with the exact H_p, not with Ω = 0
# ---------------------------------------------------------------------------------------------


def _a_dot(path: GaitPath, theta, q_of_t, t: float, s_guess: float, h: float = FD_STEP):
    """A(t) and Ȧ(t) by central differences, R from the projection following the foot."""
    pr = path.track(_foot(q_of_t(t)), s_guess, 0.05)
    ap = _mass_in_frame(theta, q_of_t(t + h), path.track(_foot(q_of_t(t + h)), pr.s, 0.05))
    am = _mass_in_frame(theta, q_of_t(t - h), path.track(_foot(q_of_t(t - h)), pr.s, 0.05))
    return pr, (ap - am) / (2 * h)


def test_skew_property_needs_the_exact_frame_term(path, theta):
    rng = np.random.default_rng(23)
    starts = []
    while len(starts) < 10:  # 7 starts on curved stretches, 3 anywhere
        s0 = rng.uniform(0.0, path.length)
        if len(starts) < 7 and abs(path.curvature(s0)) < 15.0:
            continue
        starts.append(s0)
    checked = curved = 0
    for s0 in starts:
        base = path.project(path.point(s0))
        q0 = inverse_kinematics(L1, L2, base.point + rng.uniform(-0.004, 0.004) * base.n)
        qd0 = np.linalg.solve(_jac(q0), rng.uniform(0.3, 0.7) * base.t + rng.uniform(-0.05, 0.05) * base.n)
        qdd0 = rng.uniform(-5.0, 5.0, 2)

        def q_of_t(t, q0=q0, qd0=qd0, qdd0=qdd0):
            return q0 + qd0 * t + 0.5 * qdd0 * t * t

        s = base.s
        for t in np.linspace(0.0, 0.02, 5):
            q, qd = q_of_t(t), qd0 + qdd0 * t
            assert q[1] > 8.0 * DEG
            pr, Ad = _a_dot(path, theta, q_of_t, t, s)
            s = pr.s
            om = _omega(pr, q, qd)
            _, Hp, _ = _task_dynamics(theta, q, qd, pr, om)
            _, Hp0, _ = _task_dynamics(theta, q, qd, pr, 0.0)
            Hpkg = _package_hp(theta, q, qd, pr, om)
            scale = max(np.abs(Ad).max(), np.abs(Hp).max())
            np.testing.assert_allclose(Hpkg, Hp, rtol=0, atol=1e-10 * scale)
            assert np.abs(_sym(Ad - 2 * Hp)).max() < 1e-5 * scale
            assert np.abs(_sym(Ad - 2 * Hpkg)).max() < 1e-5 * scale
            if abs(pr.kappa) > 10.0:
                assert np.abs(_sym(Ad - 2 * Hp0)).max() > 1e-2 * scale
                curved += 1
            checked += 1
    assert checked == 50 and curved >= 20


def test_skew_property_fails_only_where_curvature_is_capped(raw_path, theta):
    """Raw path, foot sliding along it through the heel-strike cusp at 0.5 m/s (d = 0, so ω = κ v_t)."""
    gains = FieldGains()
    cap = gains.curvature_cap
    v = 0.5
    sigma = np.arange(raw_path.s_at_phase(0.955), raw_path.s_at_phase(0.99), 1e-5)
    settings = ControlSettings(raw_path, gains, mode="known")
    residual, residual_true, kappa = [], [], []
    law_checked = 0
    for s0 in sigma:

        def q_of_t(t, s0=s0):
            return inverse_kinematics(L1, L2, raw_path.point(s0 + v * t))

        q = q_of_t(0.0)
        pr, Ad = _a_dot(raw_path, theta, q_of_t, 0.0, s0)
        assert abs(pr.d) < 1e-12 and abs(pr.s - s0 % raw_path.length) < 1e-9
        qd = np.linalg.solve(_jac(q), v * pr.speed * pr.t)
        om_true = _omega(pr, q, qd)
        om_capped = float(np.clip(pr.kappa, -cap, cap)) * (pr.t @ (_jac(q) @ qd))
        H_capped = _package_hp(theta, q, qd, pr, om_capped)
        H_true = _package_hp(theta, q, qd, pr, om_true)
        scale = max(np.abs(Ad).max(), np.abs(H_true).max())
        residual.append(np.abs(_sym(Ad - 2 * H_capped)).max() / scale)
        residual_true.append(np.abs(_sym(Ad - 2 * H_true)).max() / scale)
        kappa.append(abs(pr.kappa))
        if abs(pr.kappa) > 2 * cap and law_checked < 5:
            # control_law turns the frame at the capped rate: Y = β Y(ω_capped) + (1 − β) Y_G.
            out = control_law(q, qd, pr.s, theta, settings)
            c = gains.free_speed
            y_c = path_regressor(L1, L2, q, qd, pr, c, om_capped)
            y_t = path_regressor(L1, L2, q, qd, pr, c, om_true)
            y_g = path_regressor(L1, L2, q, qd, pr, 0.0, om_capped)
            assert 0.0 < out.beta < 1.0  # the raw path's knee is at ≈ 4° here
            np.testing.assert_allclose(out.Y, out.beta * y_c + (1 - out.beta) * y_g, rtol=1e-9, atol=1e-9)
            assert np.abs(out.Y - (out.beta * y_t + (1 - out.beta) * y_g)).max() > 1e-3 * np.abs(out.Y).max()
            law_checked += 1
    residual, residual_true, kappa = map(np.array, (residual, residual_true, kappa))
    violated = residual > 1e-3
    assert kappa.max() > 1e3 and law_checked == 5
    assert np.any(violated)
    assert np.all(kappa[violated] > cap)
    assert np.all(residual[kappa <= cap] < 1e-4)
    # Where the cap is active but the uncapped ω is resolvable by the finite difference, the
    # exact rate satisfies the property: the violation is the cap, not the numerics.
    moderate = (kappa > cap) & (kappa < 1e3)
    assert np.count_nonzero(moderate) >= 10
    assert np.all(residual_true[moderate] < 1e-3) and np.all(residual[moderate] > 1e-3)


# ---------------------------------------------------------------------------------------------
# Torque and modes
# ---------------------------------------------------------------------------------------------


def test_torque_is_jt_r_times_task_force(path, theta):
    rng = np.random.default_rng(24)
    gains = FieldGains()
    settings = ControlSettings(path, gains, mode="adaptive")
    for q, qd, pr in _near_path_states(path, rng, 30):
        a_hat = theta * rng.uniform(-2.0, 2.0, 8)
        out = control_law(q, qd, None, a_hat, settings)
        assert out.beta == 1.0
        R = _frame(pr)
        v_m = R.T @ (_jac(q) @ qd)
        F_total = _field(pr.d, v_m, gains)
        Y = path_regressor(L1, L2, q, qd, pr, gains.free_speed, _omega(pr, q, qd))
        want = _jac(q).T @ R @ (Y @ a_hat + F_total)
        np.testing.assert_allclose(out.tau, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
        np.testing.assert_allclose(out.F_total, F_total, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(out.v_m, v_m, rtol=1e-12, atol=1e-12)


def test_mode_known_uses_true_theta(path, theta):
    rng = np.random.default_rng(25)
    gains = _gains()
    ctrl = AdaptiveFFC(path, l1=L1, l2=L2, gains=gains, mode="known", a_hat0=np.ones(8), true_theta=theta)
    np.testing.assert_array_equal(ctrl.a_hat, theta)
    for q, qd, _pr in _near_path_states(path, rng, 10):
        tau = ctrl.step(q, qd, 1e-3)
        out = ctrl.last
        np.testing.assert_array_equal(out.a_hat_dot, np.zeros(8))
        np.testing.assert_array_equal(ctrl.a_hat, theta)
        R = _frame(out.projection)
        want = _jac(q).T @ R @ (out.Y @ theta + out.F_total)
        np.testing.assert_allclose(tau, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    # The same law with mode "known" and â = a gives the same torque as mode "adaptive" with â = a.
    q, qd, _ = _near_path_states(path, rng, 1)[0]
    t_known = control_law(q, qd, None, theta, ControlSettings(path, gains, mode="known")).tau
    t_adapt = control_law(q, qd, None, theta, ControlSettings(path, gains, mode="adaptive")).tau
    np.testing.assert_array_equal(t_known, t_adapt)


def test_mode_field_only_and_none(path, theta):
    rng = np.random.default_rng(26)
    gains = FieldGains()
    for q, qd, pr in _near_path_states(path, rng, 15):
        R = _frame(pr)
        F_total = _field(pr.d, R.T @ (_jac(q) @ qd), gains)
        field = control_law(q, qd, None, theta, ControlSettings(path, gains, mode="field_only"))
        np.testing.assert_allclose(field.tau, _jac(q).T @ R @ F_total, rtol=1e-10, atol=1e-10)
        np.testing.assert_array_equal(field.a_hat_dot, np.zeros(8))
        none = control_law(q, qd, None, theta, ControlSettings(path, gains, mode="none"))
        np.testing.assert_array_equal(none.tau, np.zeros(2))
        np.testing.assert_array_equal(none.a_hat_dot, np.zeros(8))
    q, qd, _ = _near_path_states(path, rng, 1)[0]
    for mode, expect_zero in (("field_only", False), ("none", True)):
        ctrl = AdaptiveFFC(path, gains=gains, mode=mode)
        tau = ctrl.step(q, qd, 1e-3)
        assert np.all(tau == 0.0) == expect_zero
        np.testing.assert_array_equal(ctrl.a_hat, np.zeros(8))


def test_controller_constructor_checks(path, theta):
    with pytest.raises(InvalidParameter, match="true_theta"):
        AdaptiveFFC(path, mode="known")
    with pytest.raises(InvalidParameter, match="l1"):
        AdaptiveFFC(path, l1=L1 + 0.01, l2=L2)
    with pytest.raises(InvalidParameter, match="l2"):
        AdaptiveFFC(path, l1=L1, l2=L2 - 0.01)
    with pytest.raises(InvalidParameter, match="mode"):
        AdaptiveFFC(path, mode="adaptve")
    with pytest.raises(InvalidParameter, match="a_hat0"):
        AdaptiveFFC(path, a_hat0=np.ones(7))
    assert set(CONTROL_MODES) == {"adaptive", "known", "field_only", "none"}
    AdaptiveFFC(path, l1=L1, l2=L2, mode="known", true_theta=theta)


# ---------------------------------------------------------------------------------------------
# Adaptation law (Eq. 33) and its guards
# ---------------------------------------------------------------------------------------------


def _random_spd(rng) -> np.ndarray:
    B = rng.normal(size=(8, 8))
    return B @ B.T + 0.1 * np.eye(8)


def test_adaptation_rate_is_minus_p_yt_p(path, theta):
    rng = np.random.default_rng(27)
    for P in (_random_spd(rng), np.diag(rng.uniform(0.1, 10.0, 8))):
        gains = _gains(gain=P)
        settings = ControlSettings(path, gains, mode="adaptive")
        for q, qd, _pr in _near_path_states(path, rng, 10):
            a_hat = theta * rng.uniform(-2.0, 2.0, 8)
            out = control_law(q, qd, None, a_hat, settings)
            p = out.v_m - np.array([gains.free_speed, 0.0])
            want = -P @ (out.Y.T @ p)
            assert np.abs(want).max() > 0.0
            np.testing.assert_allclose(out.a_hat_dot, want, rtol=1e-13, atol=1e-13 * np.abs(want).max())
            Y = rng.normal(size=(2, 8))
            np.testing.assert_allclose(adaptation_rate(Y, p, gains), -P @ (Y.T @ p), rtol=1e-13, atol=1e-15)


def test_adaptation_dead_zone():
    rng = np.random.default_rng(28)
    dz = 0.01
    gains = _gains(gain=np.ones(8), dead_zone=dz)
    Y = rng.normal(size=(2, 8))
    u = np.array([0.6, -0.8])
    for r in (0.0, 0.002, 0.005, dz):
        np.testing.assert_array_equal(adaptation_rate(Y, r * u, gains), np.zeros(8))
    for r in (0.011, 0.02, 0.5):
        want = -(Y.T @ (r * u)) * (1.0 - dz / r)
        np.testing.assert_allclose(adaptation_rate(Y, r * u, gains), want, rtol=1e-12)
    # Continuous in |p| across the edge of the dead zone.
    assert np.abs(adaptation_rate(Y, (dz * (1 + 1e-9)) * u, gains)).max() < 1e-9


def test_adaptation_error_gate():
    rng = np.random.default_rng(29)
    gate = 0.1
    gains = _gains(gain=np.ones(8), error_gate=gate)
    Y = rng.normal(size=(2, 8))
    u = np.array([0.8, 0.6])
    for r in (0.11, 0.5, 3.0):
        np.testing.assert_array_equal(adaptation_rate(Y, r * u, gains), np.zeros(8))
    for r in (0.01, 0.05, gate):
        np.testing.assert_allclose(adaptation_rate(Y, r * u, gains), -(Y.T @ (r * u)), rtol=1e-12)


def test_rate_projection_at_bounds():
    nom = np.asarray(NOMINAL_SCALE)
    gains = _gains(gain=np.ones(8), lower_bound=tuple(-nom), upper_bound=tuple(nom))
    a_hat = 0.5 * nom
    a_hat[1], a_hat[4] = nom[1], -nom[4]  # at the upper bound of a2, the lower bound of a5
    rate = np.array([1.0, 2.0, -3.0, 4.0, -5.0, 6.0, -7.0, 8.0])
    got = project_rate_to_bounds(a_hat, rate, gains)
    want = rate.copy()
    want[1] = want[4] = 0.0
    np.testing.assert_array_equal(got, want)
    flipped = rate.copy()
    flipped[1], flipped[4] = -2.0, 5.0  # back into the box: kept
    np.testing.assert_array_equal(project_rate_to_bounds(a_hat, flipped, gains), flipped)
    np.testing.assert_array_equal(project_rate_to_bounds(a_hat, rate, _gains(gain=np.ones(8))), rate)


def test_controller_clips_estimate_to_box(path, theta):
    rng = np.random.default_rng(30)
    nom = np.asarray(NOMINAL_SCALE)
    box = 0.5
    gains = FieldGains().replace(adaptation=AdaptationGains.scaled(1e4, 1e4, box=box))
    lo, hi = -box * nom, box * nom
    ctrl = AdaptiveFFC(path, gains=gains)
    overshoot = 0
    for q, qd, _pr in _near_path_states(path, rng, 10, qd_max=4.0):
        before = ctrl.a_hat
        ctrl.step(q, qd, 1e-3)
        out = ctrl.last
        # the law's rate: zero where it pushes out at a bound
        p = out.v_m - np.array([gains.free_speed, 0.0])
        raw = -gains.adaptation.P @ (out.Y.T @ p)
        raw[(before >= hi) & (raw > 0)] = 0.0
        raw[(before <= lo) & (raw < 0)] = 0.0
        np.testing.assert_allclose(out.a_hat_dot, raw, rtol=1e-12, atol=1e-12 * np.abs(raw).max())
        unclipped = before + 1e-3 * out.a_hat_dot
        overshoot += np.any(unclipped > hi) or np.any(unclipped < lo)
        np.testing.assert_allclose(ctrl.a_hat, np.clip(unclipped, lo, hi), rtol=1e-14, atol=0)
        assert np.all(ctrl.a_hat >= lo) and np.all(ctrl.a_hat <= hi)
    assert overshoot >= 3


def test_freeze_unfreeze_and_reset(path, theta):
    rng = np.random.default_rng(31)
    states = _near_path_states(path, rng, 4)
    a0 = 0.5 * theta
    ctrl = AdaptiveFFC(path, gains=_gains(), a_hat0=a0)
    np.testing.assert_array_equal(ctrl.a_hat, a0)
    ctrl.step(states[0][0], states[0][1], 1e-3)
    a1 = ctrl.a_hat
    assert np.abs(a1 - a0).max() > 0.0
    ctrl.freeze()
    ctrl.step(states[1][0], states[1][1], 1e-3)
    np.testing.assert_array_equal(ctrl.a_hat, a1)
    np.testing.assert_array_equal(ctrl.last.a_hat_dot, np.zeros(8))
    ctrl.unfreeze()
    ctrl.step(states[2][0], states[2][1], 1e-3)
    np.testing.assert_allclose(ctrl.a_hat, a1 + 1e-3 * ctrl.last.a_hat_dot, rtol=1e-15, atol=0)
    assert np.abs(ctrl.a_hat - a1).max() > 0.0
    ctrl.reset_adaptation()
    np.testing.assert_array_equal(ctrl.a_hat, a0)
    ctrl.reset_adaptation(theta)
    np.testing.assert_array_equal(ctrl.a_hat, theta)
    with pytest.raises(InvalidParameter):
        ctrl.reset_adaptation(np.ones(3))
    # The copy handed out is not the controller's state.
    ctrl.a_hat[:] = 0.0
    np.testing.assert_array_equal(ctrl.a_hat, theta)


def test_adaptation_freezes_at_low_assistance(path, theta):
    rng = np.random.default_rng(32)
    gains = _gains()
    q, qd, _ = _near_path_states(path, rng, 1)[0]
    full = control_law(q, qd, None, theta, ControlSettings(path, gains))
    low = control_law(q, qd, None, theta, ControlSettings(path, gains, field_scale=0.1))
    off = control_law(q, qd, None, theta, ControlSettings(path, gains, adapt=False))
    assert np.abs(full.a_hat_dot).max() > 0.0
    np.testing.assert_array_equal(low.a_hat_dot, np.zeros(8))
    np.testing.assert_array_equal(off.a_hat_dot, np.zeros(8))
    np.testing.assert_allclose(low.F_total, 0.1 * full.F_total, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# The knee singularity
# ---------------------------------------------------------------------------------------------


def test_singularity_fade_shape():
    assert singularity_fade(6.0 * DEG) == 1.0
    assert singularity_fade(3.0 * DEG) == 0.0
    for q2 in (6.01, 10.0, 45.0, 90.0, 170.0, -7.0):
        assert singularity_fade(q2 * DEG) == 1.0
    for q2 in (0.0, 1.0, 2.99, -1.0):
        assert singularity_fade(q2 * DEG) == 0.0
    grid = np.linspace(0.0, 8.0 * DEG, 8001)
    beta = np.array([singularity_fade(x) for x in grid])
    assert np.all(np.diff(beta) >= 0.0)
    assert np.all(beta >= 0.0) and np.all(beta <= 1.0)
    # Continuous: no jump larger than the smoothstep's slope allows on this grid.
    slope_bound = 1.5 / (math.sin(6 * DEG) - math.sin(3 * DEG))
    assert np.abs(np.diff(beta)).max() <= 1.01 * slope_bound * (grid[1] - grid[0])
    mid = [singularity_fade(x * DEG) for x in (3.5, 4.5, 5.5)]
    assert 0.0 < mid[0] < mid[1] < mid[2] < 1.0


@pytest.mark.parametrize("q2_deg", [2.0, 0.0, -1.5])
def test_control_law_at_the_singularity(path, theta, q2_deg):
    rng = np.random.default_rng(33)
    gains = _gains()
    settings = ControlSettings(path, gains, mode="adaptive")
    for q1_deg in (170.0, 180.0, 190.0):
        q = np.array([q1_deg * DEG, q2_deg * DEG])
        qd = rng.uniform(-2.0, 2.0, 2)
        out = control_law(q, qd, None, theta, settings)
        assert out.beta == 0.0
        assert np.all(np.isfinite(out.tau)) and np.all(np.isfinite(out.F))
        np.testing.assert_array_equal(out.a_hat_dot, np.zeros(8))
        # What stays on: the field through Jᵀ, the gravity compensation and the knee guard.
        F_total = _field(out.projection.d, _frame(out.projection).T @ (_jac(q) @ qd), gains)
        want = _jac(q).T @ _frame(out.projection) @ F_total + leg_model.gravity_vector(theta, q)
        guard = KNEE_GUARD_STIFFNESS * (6.0 - q2_deg) * DEG - KNEE_GUARD_DAMPING * qd[1] * min(1.0, 6.0 - q2_deg)
        want = want + np.array([0.0, guard])
        assert out.tau_knee_guard == pytest.approx(guard)
        np.testing.assert_allclose(out.tau, want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("q2_deg", [-1.5, 0.0, 2.0, 3.0, 4.5, 5.9, 6.0, 30.0, 90.0])
def test_the_reported_force_and_joint_torque_make_up_the_torque(path, theta, q2_deg):
    """τ = Jᵀ R F + τ_joint across the singularity fade: where β = 0 the gravity compensation (W_G â, no task
    force: J⁻ᵀ is not formed) is reported in τ_joint with the knee guard; elsewhere τ_joint is the guard alone."""
    rng = np.random.default_rng(34)
    settings = ControlSettings(path, _gains(), mode="adaptive", compensation_scale=0.7)
    for q1_deg in (170.0, 185.0):
        q = np.array([q1_deg * DEG, q2_deg * DEG])
        qd = rng.uniform(-2.0, 2.0, 2)
        out = control_law(q, qd, None, theta, settings)
        rebuilt = _jac(q).T @ _frame(out.projection) @ out.F + out.tau_joint
        np.testing.assert_allclose(out.tau, rebuilt, rtol=1e-9, atol=1e-9)
        gravity = 0.7 * leg_model.gravity_vector(theta, q)
        if out.beta == 0.0:
            np.testing.assert_allclose(out.tau_joint, gravity + np.array([0.0, out.tau_knee_guard]), rtol=1e-12)
            assert np.abs(gravity).max() > 1.0  # what τ would lack if only F were counted
        else:
            np.testing.assert_array_equal(out.tau_joint, [0.0, out.tau_knee_guard])


@pytest.fixture(scope="module")
def sampled_from_singular(leg, path):
    return simulate_sampled(leg, path, FieldGains(), np.array([180.0, 2.0]) * DEG, 8.0)


def test_sampled_run_leaves_the_singular_start(sampled_from_singular):
    res = sampled_from_singular
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.qd)) and np.all(np.isfinite(res.tau))
    assert np.all(np.isfinite(res.a_hat)) and np.all(np.isfinite(res.d))
    assert res.q[0, 1] == pytest.approx(2.0 * DEG)
    early = res.t <= 1.0
    assert np.any(res.q[early, 1] > 6.0 * DEG)
    # Tracking in millimetres over the last 2 s (the tunnel is ±5 cm: staying inside it says little).
    # docs/simulate.md: 1.9–2.2 mm steady from the paper's start; from this singular start the transient is
    # longer (measured over 6–8 s: RMS 2.55 mm, peak 5.07 mm).
    late = res.t >= res.t[-1] - 2.0
    assert np.count_nonzero(late) == 2001
    rms, peak = np.sqrt(np.mean(res.d[late] ** 2)), np.abs(res.d[late]).max()
    assert rms < 3.5e-3 and peak < 8e-3, f"RMS |d| {1e3 * rms:.2f} mm, peak {1e3 * peak:.2f} mm over the last 2 s"


def test_sampled_run_does_not_hyperextend_the_knee(sampled_from_singular):
    assert sampled_from_singular.q[:, 1].min() > -1.0 * DEG


@pytest.mark.parametrize("mode", ["known", "field_only", "adaptive"])
def test_knee_guard_keeps_the_knee_flexed_from_the_paper_start(leg, path, mode):
    """Without the guard the knee crossed q2 = 0 in mid-stance (reach margin 3.7 mm) into a mirrored
    posture at q2 ≈ −66° (known) or −28° each cycle (field only)."""
    res = simulate_sampled(leg, path, FieldGains(), np.array([170.0, 25.0]) * DEG, 4.0, mode=mode)
    assert res.q[:, 1].min() > 2.0 * DEG


def test_knee_guard_is_zero_above_six_degrees_and_flexes_below():
    assert knee_guard(6.5 * DEG, -3.0) == 0.0
    assert knee_guard(6.0 * DEG, -3.0) == 0.0
    assert knee_guard(4.0 * DEG, 0.0) == pytest.approx(KNEE_GUARD_STIFFNESS * 2.0 * DEG)
    assert knee_guard(-2.0 * DEG, -1.0) > knee_guard(-2.0 * DEG, 0.0) > 0.0  # damps further extension


# ---------------------------------------------------------------------------------------------
# Lyapunov function along continuous-time runs (Eq. 21, 34)
# ---------------------------------------------------------------------------------------------


def _assert_non_increasing(V: np.ndarray) -> None:
    assert np.all(np.isfinite(V)) and V[0] > 0.0
    assert np.diff(V).max() <= 1e-6 * V[0], f"V increases by {np.diff(V).max() / V[0]:.3g}·V(0)"


def test_lyapunov_known_parameters_default_gains(leg, path, theta):
    gains = FieldGains()
    q0, qd0 = _start(path, 1.0, 0.005, gains.free_speed)
    res = simulate_continuous(leg, path, gains, q0, 2.0, qd0=qd0, mode="known", **TIGHT)
    assert res.q[:, 1].min() > 6.0 * DEG  # β = 1 throughout: the law is exactly Eq. 28–36
    V = _lyapunov(res, path, gains, theta)
    _assert_non_increasing(V)
    assert V[-1] < 1e-3 * V[0]
    np.testing.assert_array_equal(res.a_hat, np.tile(theta, (len(res.t), 1)))


@pytest.mark.parametrize("offset", [0.005, 0.012])
def test_lyapunov_known_parameters_paper_gains(leg, path, theta, offset):
    """5 mm: inside the 1 cm tunnel; 12 mm: from rest outside it, so φ switches on the way in."""
    gains = FieldGains.paper()
    q0, qd0 = _start(path, 1.0, offset, gains.free_speed)
    if offset > gains.tunnel_half_width:
        qd0 = np.zeros(2)
    res = simulate_continuous(leg, path, gains, q0, 1.5, qd0=qd0, mode="known", **TIGHT)
    assert res.q[:, 1].min() > 6.0 * DEG
    V = _lyapunov(res, path, gains, theta)
    _assert_non_increasing(V)
    assert V[-1] < 0.1 * V[0]
    inside = np.abs(res.d) <= gains.tunnel_half_width
    assert inside[-1] and (offset < gains.tunnel_half_width) == bool(inside[0])


def test_lyapunov_fails_without_the_frame_term(leg, path, theta):
    gains = FieldGains()
    q0, qd0 = _start(path, 1.0, 0.005, gains.free_speed)
    res = simulate_continuous(leg, path, gains, q0, 1.0, qd0=qd0, mode="known", exact_frame=False, **TIGHT)
    V = _lyapunov(res, path, gains, theta)
    dV = np.diff(V)
    rising = dV > 1e-4 * V[0]
    assert np.any(rising)
    # The increase happens with the knee well flexed (β = 1): it is the missing A Ω term, not the fade.
    k = int(np.argmax(rising))
    assert np.all(res.q[: k + 2, 1] > 6.0 * DEG)


@pytest.mark.parametrize("perturbed", [False, True])
def test_lyapunov_with_adaptation(leg, path, theta, perturbed):
    gains = _gains()  # dead zone 0, no error gate, no box: Eq. 33 as is
    ad = gains.adaptation
    assert ad.dead_zone == 0.0 and ad.error_gate is None and ad.lower_bound is None
    rng = np.random.default_rng(34)
    a0 = theta * (1.0 + 0.3 * rng.uniform(-1.0, 1.0, 8)) if perturbed else np.zeros(8)
    q0, qd0 = _start(path, 1.0, 0.005, gains.free_speed)
    res = simulate_continuous(leg, path, gains, q0, 2.0, qd0=qd0, mode="adaptive", a_hat0=a0, **TIGHT)
    assert res.q[:, 1].min() > 6.0 * DEG
    assert np.abs(res.a_hat[-1] - a0).max() > 0.1  # it did adapt
    _assert_non_increasing(_lyapunov(res, path, gains, theta, P=ad.P))
    if not perturbed:
        # Without the estimate term the same V rises: the adaptation term is what keeps V̇ ≤ 0.
        V_field = _lyapunov(res, path, gains, theta)
        assert np.diff(V_field).max() > 1e-3 * V_field[0]


def test_lyapunov_with_adaptation_paper_gains(leg, path, theta):
    gains = FieldGains.paper().replace(adaptation=AdaptationGains.scaled(5.0, 5.0))
    q0, qd0 = _start(path, 1.0, 0.005, gains.free_speed)
    res = simulate_continuous(leg, path, gains, q0, 1.0, qd0=qd0, mode="adaptive", **TIGHT)
    assert res.q[:, 1].min() > 6.0 * DEG
    _assert_non_increasing(_lyapunov(res, path, gains, theta, P=gains.adaptation.P))


def test_skew_property_fails_only_where_the_focus_guard_acts(path, theta):
    """On the regularized reference the projection stops being smooth near the centre of curvature of
    its tightest turn (1 − κd → 0: the closest point races round the turn, and the law and the
    projection bound 1 − κd below by MIN_FOCUS). There Ȧ − 2H_p is no longer skew, so V may rise;
    at the same place 5 and 10 mm from the path it is skew."""
    from exoffc_core.model.gait_path import MIN_FOCUS

    s_grid = np.linspace(0.0, path.length, 4000, endpoint=False)
    s0 = float(s_grid[np.argmax([path.curvature(s) for s in s_grid])])
    base = path.project(path.point(s0))
    assert base.kappa > 45.0
    results = {}
    for d in (0.005, 0.010, 0.99 / base.kappa):  # 1 − κd ≈ 0.76, 0.52, 0.01
        q0 = inverse_kinematics(L1, L2, base.point + d * base.n)
        qd0 = np.linalg.solve(_jac(q0), 0.05 * base.t)

        def q_of_t(t, q0=q0, qd0=qd0):
            return q0 + qd0 * t

        pr, Ad = _a_dot(path, theta, q_of_t, 0.0, base.s, h=1e-6)
        assert abs((pr.s - base.s + path.length / 2) % path.length - path.length / 2) < 1e-6 and abs(pr.d - d) < 1e-6
        v_t = pr.t @ (_jac(q0) @ qd0)
        omega_law = pr.kappa * v_t / max(1.0 - pr.kappa * pr.d, MIN_FOCUS)
        H_law = _package_hp(theta, q0, qd0, pr, omega_law)
        scale = max(np.abs(Ad).max(), np.abs(H_law).max())
        results[round(1.0 - pr.kappa * pr.d, 2)] = np.abs(_sym(Ad - 2 * H_law)).max() / scale
    guarded = [r for focus, r in results.items() if focus < MIN_FOCUS]
    smooth = [r for focus, r in results.items() if focus >= MIN_FOCUS]
    assert len(guarded) == 1 and len(smooth) == 2
    assert all(r < 1e-4 for r in smooth), results
    assert guarded[0] > 1e-2, results


def test_the_compiled_law_is_ready_before_the_first_tick():
    """Built, the loop has compiled (or loaded) the law for the types every tick passes: the ticks, a mode
    change, a ramp that blends and a gain change compile nothing. In a fresh process, so that nothing
    else compiled it first."""
    import subprocess
    import sys

    script = """
from exoffc_core.control.law_kernel import leg_law
from exoffc_core.control.gains import FieldGains
from exoffc_core.runtime.tick_kernel import loop_tick
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
print(len(leg_law.signatures), len(loop_tick.signatures))
loop = build_loop(LoopConfig(history_seconds=1.0), clock=FakeClock())
print(len(leg_law.signatures), len(loop_tick.signatures))
loop.run_for(0.2)
loop.submit(C.SetMode(mode="field_only"))
loop.run_for(0.05)
loop.submit(C.SetGains(gains=FieldGains().replace(normal_exponent=3)))
loop.run_for(0.3)
print(len(leg_law.signatures), len(loop_tick.signatures), loop.controller.last is not None)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.split("\n")[:3] == ["0 0", "1 1", "1 1 True"], out.stdout + out.stderr
