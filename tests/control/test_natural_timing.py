"""Natural timing (formulation §Extension 1): the speed profile c(σ) = f g(σ) and the law that pushes toward it.

The profile against its definition (the reference's own dσ/dϕ, floored, smoothed, one cycle in exactly 1 / f), and
the law's Lyapunov property with c'(σ) ≠ 0: at random near-path states with the true parameters the closed loop's
V = ½ pᵀ A p + K_n dⁿ⁺¹/(n + 1), p = v_m − [c(σ), 0], has V̇ = −K_dt φ (v_t − c)² − K_dn ḋ², V̇ taken here as the
derivative of V along the closed loop's vector field (central difference) with V built from independent parts:
the global projection, the leg model's mass matrix, the path's profile. Without the new term A [c'σ̇, 0] the same
V̇ is off (negative control).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from exoffc_core.control.force_field import force_field
from exoffc_core.control.gains import FieldGains
from exoffc_core.control.law import ControlSettings, control_law
from exoffc_core.errors import InvalidParameter
from exoffc_core.model import leg_model
from exoffc_core.model.gait_path import WHOLE_STEP, GaitPath
from exoffc_core.model.kinematics import inverse_kinematics
from exoffc_core.model.leg_model import LegModel
from exoffc_core.model.speed_profile import SpeedProfileSettings, cycle_time, shape_spline

L1, L2 = 0.494, 0.405
DEG = math.pi / 180.0
CADENCE = 0.4
"""[gait cycles/s]: 48 steps/min."""


@pytest.fixture(scope="module")
def path() -> GaitPath:
    return GaitPath.normative(L1, L2)


@pytest.fixture(scope="module")
def theta() -> np.ndarray:
    leg = LegModel()
    assert (leg.l1, leg.l2) == (L1, L2)
    return np.array(leg.theta)


def natural(cadence: float = CADENCE) -> FieldGains:
    return FieldGains().replace(cadence=cadence)


# ---------------------------------------------------------------------------------------------- the profile


def test_one_cycle_of_the_profile_takes_one_over_the_cadence(path):
    g = path.speed_shape_spline
    for f in (0.2, CADENCE, 1.0):
        one_cycle = quad(lambda s, f=f: 1.0 / (f * path.speed_shape(s)[0]), 0.0, path.length, limit=400,
                         epsabs=1e-12)[0]  # fmt: skip
        assert one_cycle == pytest.approx(1.0 / f, rel=1e-6)
        assert cycle_time(g, f) == pytest.approx(1.0 / f, rel=1e-12)
    assert natural().cycle_time(path.length) == pytest.approx(1.0 / CADENCE, rel=1e-15)
    assert FieldGains().cycle_time(path.length) == pytest.approx(path.length / 0.5, rel=1e-15)


def test_the_profile_is_the_reference_s_own_timing_floored_and_smoothed(path):
    """Away from the floor the shape follows dσ/dϕ (its ratio to it within 15 % over most of the loop); at heel strike,
    where the reference almost stops (2 % of its mean speed), the floor holds it at ≥ 0.2 of the mean, and it is
    C¹ across every knot."""
    s = np.linspace(0.0, path.length, 3000, endpoint=False)
    g = np.array([path.speed_shape(x)[0] for x in s])
    h = 1e-7
    rate = np.array([(path.gait_phase(x + h) - path.gait_phase(x - h)) % 1.0 / (2 * h) for x in s])  # dϕ/dσ
    own = 1.0 / rate
    k = np.mean(g[own > 0.6 * own.mean()] / own[own > 0.6 * own.mean()])
    ratio = g / (k * own)
    fast = own > 0.6 * own.mean()
    assert np.mean(np.abs(ratio[fast] - 1.0) < 0.15) > 0.9
    assert own.min() < 0.05 * own.mean()  # the raw timing nearly stops
    assert g.min() >= 0.2 * k * own.mean() * 0.99
    assert g.min() > 0.0
    knots = path.speed_shape_spline.x[1:-1]
    for x in knots[::17]:
        left, right = path.speed_shape(x - 1e-9), path.speed_shape(x + 1e-9)
        assert left[0] == pytest.approx(right[0], rel=1e-7)
        assert left[1] == pytest.approx(right[1], rel=1e-5, abs=1e-6)


def test_the_slope_is_the_derivative_of_the_shape(path):
    rng = np.random.default_rng(40)
    for s in rng.uniform(0.0, path.length, 50):
        h = 1e-6
        numeric = (path.speed_shape(s + h)[0] - path.speed_shape(s - h)[0]) / (2 * h)
        assert path.speed_shape(s)[1] == pytest.approx(numeric, rel=1e-5, abs=1e-6)


def test_profile_settings_are_checked():
    with pytest.raises(InvalidParameter, match="floor_fraction"):
        SpeedProfileSettings(floor_fraction=1.2)
    with pytest.raises(InvalidParameter, match="smoothing"):
        SpeedProfileSettings(smoothing=-0.01)
    with pytest.raises(InvalidParameter, match="finite"):
        shape_spline(np.linspace(0.0, 1.0, 5), np.array([1.0, np.nan, 1.0, 1.0]))


def test_cadence_is_validated():
    with pytest.raises(ValueError, match="cadence"):
        FieldGains(cadence=5.0)
    with pytest.raises(ValueError, match="cadence"):
        FieldGains(cadence=0.0)


# ---------------------------------------------------------------------------------------------- the law


def _foot(q):
    q12 = q[0] + q[1]
    return np.array([L1 * math.sin(q[0]) + L2 * math.sin(q12), L1 * math.cos(q[0]) + L2 * math.cos(q12)])


def _jac(q):
    c1, s1, c12, s12 = math.cos(q[0]), math.sin(q[0]), math.cos(q[0] + q[1]), math.sin(q[0] + q[1])
    return np.array([[L1 * c1 + L2 * c12, L2 * c12], [-L1 * s1 - L2 * s12, -L2 * s12]])


def _lyapunov(path, gains, theta, q, qd) -> float:
    """V = ½ pᵀ A p + K_n dⁿ⁺¹/(n + 1) at (q, q̇): the global projection, A = Rᵀ J⁻ᵀ M J⁻¹ R, p = Rᵀ J q̇ − [c(σ), 0]."""
    pr = path.project(_foot(q))
    R = np.column_stack([pr.t, pr.n])
    Ji = np.linalg.inv(_jac(q))
    A = R.T @ Ji.T @ leg_model.mass_matrix(theta, L1, q) @ Ji @ R
    c = gains.cadence * path.speed_shape(pr.s)[0]
    p = R.T @ (_jac(q) @ qd) - np.array([c, 0.0])
    n = gains.normal_exponent
    return 0.5 * p @ A @ p + gains.normal_stiffness * pr.d ** (n + 1) / (n + 1)


def _states(path, rng, n):
    """Near-path states (foot up to ±3 cm off the path, q2 > 8°, |κ| under the cap, clear of the centre of curvature)
    where c'(σ) is not small."""
    out = []
    while len(out) < n:
        s0 = rng.uniform(0.0, path.length)
        base = path.project(path.point(s0))
        q = inverse_kinematics(L1, L2, base.point + rng.uniform(-0.03, 0.03) * base.n)
        pr = path.project(_foot(q))
        if q[1] < 8.0 * DEG or 1.0 - pr.kappa * pr.d < 0.2 or abs(pr.kappa) > 45.0:
            continue
        if abs(CADENCE * path.speed_shape(pr.s)[1]) < 0.3:  # dc/dσ [1/s]
            continue
        out.append((q, rng.uniform(-3.0, 3.0, 2)))
    return out


def _v_dot(path, gains, theta, q, qd, tau, h=1e-6) -> float:
    # dV/dt along the closed loop's vector field (q̇, q̈(τ)), central difference.
    qdd = leg_model.forward_dynamics(theta, L1, q, qd, tau)
    up = _lyapunov(path, gains, theta, q + h * qd, qd + h * qdd)
    down = _lyapunov(path, gains, theta, q - h * qd, qd - h * qdd)
    return (up - down) / (2 * h)


def _rate_errors(path, gains, theta, q, qd, out) -> tuple[float, float, float]:
    """At one state: V̇ of the law against −K_dt φ (v_t − c)² − K_dn ḋ², relative; the same for the law without
    A [c'σ̇, 0] (τ less Jᵀ R A [c' σ̇, 0], the negative control); and c'(σ) [1/s] there."""
    pr = out.projection
    c, dc = gains.cadence * np.array(path.speed_shape(pr.s))
    v_t, v_n = out.v_m
    phi = 1.0 if abs(pr.d) <= gains.tunnel_half_width else 0.0
    want = -gains.tangential_damping * phi * (v_t - c) ** 2 - gains.normal_damping * v_n**2
    R = np.column_stack([pr.t, pr.n])
    Ji = np.linalg.inv(_jac(q))
    A = R.T @ Ji.T @ leg_model.mass_matrix(theta, L1, q) @ Ji @ R
    tau_without = out.tau - _jac(q).T @ R @ (A @ np.array([dc * out.s_dot, 0.0]))
    with_term = abs(_v_dot(path, gains, theta, q, qd, out.tau) - want) / abs(want)
    return with_term, abs(_v_dot(path, gains, theta, q, qd, tau_without) - want) / abs(want), float(dc)


def test_lyapunov_rate_with_natural_timing_and_its_negative_control(path, theta):
    gains = natural()
    settings = ControlSettings(path, gains, mode="known")
    rng = np.random.default_rng(41)
    worst, off = 0.0, []
    for q, qd in _states(path, rng, 32):
        out = control_law(q, qd, None, theta, settings)
        assert out.beta == 1.0 and out.tau_knee_guard == 0.0
        with_term, without, _ = _rate_errors(path, gains, theta, q, qd, out)
        worst = max(worst, with_term)
        off.append(without)
    print(f"\nV̇ worst relative error {worst:.2e}; without the term: median {np.median(off):.2e}, min {min(off):.2e}")
    assert worst <= 1e-5
    assert np.median(off) > 1e-3, "the new term matters at these states"


def test_natural_field_pushes_toward_the_profile(path):
    """F_t = φ K_dt (c(σ) − v_t): zero at v_t = c(σ), whatever K_ft; the constant form keeps K_ft − K_dt v_t."""
    gains = natural().replace(tangential_push=7.0)
    for s in np.linspace(0.0, path.length, 7, endpoint=False):
        c = gains.cadence * path.speed_shape(s)[0]
        assert force_field(0.01, np.array([c, 0.0]), gains, c)[0] == pytest.approx(0.0, abs=1e-12)
        assert force_field(0.01, np.array([0.0, 0.0]), gains, c)[0] == pytest.approx(gains.tangential_damping * c)
    with pytest.raises(InvalidParameter, match="target speed"):
        force_field(0.01, np.zeros(2), gains)
    constant = FieldGains()
    assert force_field(0.0, np.array([0.2, 0.0]), constant)[0] == constant.tangential_push - 100.0 * 0.2


def test_lyapunov_rate_over_the_whole_cycle_of_the_whole_step_reference(theta):
    """Issue 15 item 3: on the whole-step reference the identity holds over the whole cycle. 64 states, one in each
    64th of the loop, the foot up to ±4 mm off the path (about three times the tracking target): none is left out,
    and the knee stays out of the band below 6° where the fade and the guard act, by the reference's own margin."""
    path = GaitPath.normative(L1, L2, regularization=WHOLE_STEP)
    gains = FieldGains.natural(steps_per_min=120.0 * CADENCE)  # its κ cap lies above the reference's turn
    assert gains.curvature_cap >= max(abs(path.curvature(s)) for s in np.linspace(0, path.length, 2048))
    settings = ControlSettings(path, gains, mode="known")
    rng = np.random.default_rng(43)
    worst, q2_min, off = 0.0, math.inf, []
    for k in range(64):
        base = path.project(path.point((k + rng.uniform()) * path.length / 64))
        q = inverse_kinematics(L1, L2, base.point + rng.uniform(-0.004, 0.004) * base.n)
        qd = rng.uniform(-3.0, 3.0, 2)
        out = control_law(q, qd, None, theta, settings)
        q2_min = min(q2_min, float(q[1]))
        assert out.beta == 1.0 and out.tau_knee_guard == 0.0, (k, math.degrees(q[1]))
        pr = out.projection
        assert 1.0 - pr.kappa * pr.d >= 0.2  # clear of the centre of curvature: by κ ≤ 150 1/m and |d| ≤ 4 mm
        with_term, without, dc = _rate_errors(path, gains, theta, q, qd, out)
        worst = max(worst, with_term)
        if abs(dc) > 0.3:  # where c' matters, the law without A [c'σ̇, 0] misses
            off.append(without)
    print(f"\nwhole cycle: V̇ worst {worst:.2e}, knee ≥ {math.degrees(q2_min):.1f}°, {len(off)} states with |c'| > 0.3")
    assert worst <= 1e-5
    assert q2_min > 6.0 * DEG + math.radians(2.0)  # 8.6° measured: 13° less what 4 mm off the path takes
    assert len(off) >= 10 and np.median(off) > 1e-3
