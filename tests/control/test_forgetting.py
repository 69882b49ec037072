"""Adaptation that yields (formulation §Extension 2): forgetting, and a compensation level the adaptation cannot undo.

Forgetting is â̇ = −P (Yᵀ p + Σ (â − â_0)) with Σ = diag(ρ_i / P_ii). Checked against an independent computation of
the rate, and through the Lyapunov function V = ½ pᵀ A p + K_n dⁿ⁺¹/(n + 1) + ½ ãᵀ P⁻¹ ã, whose derivative along the
closed loop with the estimate â applied must be −K_dt φ (v_t − c)² − K_dn ḋ² − ãᵀ Σ (â − â_0) at random near-path
states (the state part taken by central difference along the leg's vector field, as in ``test_natural_timing``).
The guards say when the term runs: with the gradient's dead zone (inside it too), not through the error gate, not
when adaptation holds (frozen, a compensation level below 1), and on hardware only where the gain set allows it.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_natural_timing import _states, _v_dot, natural

from exoffc_core.control.gains import MAX_FORGETTING_RATE, NOMINAL_SCALE, AdaptationGains, FieldGains
from exoffc_core.control.law import ControlSettings, adaptation_rate, control_law
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.leg_model import LegModel

RHO = (0.3, 0.1, 0.2, 0.4, 0.5, 0.25, 0.15, 0.35)
"""Forgetting rates [1/s], different per parameter so a mix-up of entries shows."""


@pytest.fixture(scope="module")
def path() -> GaitPath:
    return GaitPath.normative()


@pytest.fixture(scope="module")
def theta() -> np.ndarray:
    return np.array(LegModel().theta)


def _spd(rng) -> np.ndarray:
    B = rng.normal(size=(8, 8)) * np.asarray(NOMINAL_SCALE)
    return B @ B.T + np.diag(np.asarray(NOMINAL_SCALE) ** 2)


def _forgetting(P: np.ndarray, target=None, **kw) -> AdaptationGains:
    return AdaptationGains(gain=P, forgetting_rate=RHO, forgetting_target=target, **kw)


def test_the_rate_is_minus_p_times_the_gradient_plus_sigma_times_the_estimate_s_offset():
    rng = np.random.default_rng(51)
    for P in (np.diag(rng.uniform(0.1, 10.0, 8)), _spd(rng)):
        a0 = rng.normal(size=8)
        gains = FieldGains().replace(adaptation=_forgetting(P, tuple(a0)))
        sigma = np.asarray(RHO) / np.diag(P)
        for _ in range(5):
            Y, p, a_hat = rng.normal(size=(2, 8)), rng.normal(size=2), rng.normal(size=8) * 3.0
            want = -P @ (Y.T @ p + sigma * (a_hat - a0))
            np.testing.assert_allclose(adaptation_rate(Y, p, gains, a_hat), want, rtol=1e-12, atol=1e-12)


def test_with_the_leg_still_on_target_each_estimate_decays_at_its_own_rate():
    """p = 0, diagonal P: â̇_i = −ρ_i (â_i − â_0,i), the time constant 1/ρ_i whatever P_ii."""
    rng = np.random.default_rng(52)
    P = np.diag(rng.uniform(1e-3, 1e4, 8))
    a0 = rng.normal(size=8)
    gains = FieldGains().replace(adaptation=_forgetting(P, tuple(a0)))
    a_hat = rng.normal(size=8)
    got = adaptation_rate(rng.normal(size=(2, 8)), np.zeros(2), gains, a_hat)
    np.testing.assert_allclose(got, -np.asarray(RHO) * (a_hat - a0), rtol=1e-12)


def test_forgetting_runs_inside_the_dead_zone_and_not_through_the_error_gate():
    rng = np.random.default_rng(53)
    P = np.diag(rng.uniform(0.5, 2.0, 8))
    dz, gate = 0.01, 0.2
    gains = FieldGains().replace(adaptation=_forgetting(P, dead_zone=dz, error_gate=gate))
    Y, a_hat, u = rng.normal(size=(2, 8)), rng.normal(size=8), np.array([0.6, -0.8])
    forget = -np.asarray(RHO) * a_hat
    for r in (0.0, 0.004, dz):  # inside the zone: forgetting alone
        np.testing.assert_allclose(adaptation_rate(Y, r * u, gains, a_hat), forget, rtol=1e-12)
    for r in (0.02, 0.1, gate):  # above it: the shrunk gradient and forgetting
        want = -P @ (Y.T @ (r * u)) * (1.0 - dz / r) + forget
        np.testing.assert_allclose(adaptation_rate(Y, r * u, gains, a_hat), want, rtol=1e-12)
    # Continuous at the zone's edge, and held altogether through the gate.
    np.testing.assert_allclose(adaptation_rate(Y, dz * (1 + 1e-9) * u, gains, a_hat), forget, rtol=1e-7)
    np.testing.assert_array_equal(adaptation_rate(Y, 1.01 * gate * u, gains, a_hat), np.zeros(8))


def test_lyapunov_rate_with_forgetting_and_its_negative_control(path, theta):
    rng = np.random.default_rng(54)
    worst, off = 0.0, []
    states = _states(path, rng, 32)
    for k, (q, qd) in enumerate(states):
        # A small P, so Σ = ρ / P_ii weighs about as much as the field's dissipation at these rates.
        P = 1e-3 * (_spd(rng) if k % 2 else np.diag(rng.uniform(0.5, 2.0, 8) * np.asarray(NOMINAL_SCALE) ** 2))
        a0 = np.asarray(theta) * rng.uniform(-0.5, 0.5, 8)
        gains = natural().replace(adaptation=_forgetting(P, tuple(a0)))
        ad = gains.adaptation
        assert ad.dead_zone == 0.0 and ad.error_gate is None and ad.lower_bound is None
        a_hat = np.asarray(theta) * (1.0 + rng.uniform(-1.0, 1.0, 8))
        out = control_law(q, qd, None, a_hat, ControlSettings(path, gains))
        assert out.beta == 1.0 and out.tau_knee_guard == 0.0
        err = a_hat - theta
        got = _v_dot(path, gains, theta, q, qd, out.tau) + err @ np.linalg.solve(P, out.a_hat_dot)
        pr = out.projection
        c = gains.cadence * path.speed_shape(pr.s)[0]
        v_t, v_n = out.v_m
        phi = 1.0 if abs(pr.d) <= gains.tunnel_half_width else 0.0
        dissipation = gains.tangential_damping * phi * (v_t - c) ** 2 + gains.normal_damping * v_n**2
        want = -dissipation - err @ (ad.forgetting_weights * (a_hat - a0))
        worst = max(worst, abs(got - want) / abs(want))
        off.append(abs(got + dissipation) / abs(want))  # Eq. 33's identity V̇ = −W, which forgetting breaks
    print(f"\nV̇ worst relative error {worst:.2e}; against −W alone: median {np.median(off):.2e}")
    assert worst <= 1e-5
    assert np.median(off) > 1e-2, "the forgetting term matters at these states"


def _settings(path, gains, **kw) -> ControlSettings:
    return ControlSettings(path, gains, **kw)


def test_forgetting_runs_only_while_adaptation_runs_and_on_hardware_only_where_allowed(path, theta):
    rng = np.random.default_rng(55)
    q, qd = _states(path, rng, 1)[0]
    ad = _forgetting(np.diag(np.asarray(NOMINAL_SCALE) ** 2))
    gains = FieldGains().replace(adaptation=ad)
    a_hat = 0.5 * theta

    def rate(g: FieldGains, **kw) -> np.ndarray:
        return control_law(q, qd, None, a_hat, _settings(path, g, **kw)).a_hat_dot

    plain = FieldGains().replace(adaptation=AdaptationGains(gain=ad.gain))
    on = rate(gains)
    np.testing.assert_allclose(on - rate(plain), -np.asarray(RHO) * a_hat, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(rate(gains, on_hardware=True), rate(plain))
    allowed = gains.replace(adaptation=ad.model_copy(update={"forgetting_on_hardware": True}))
    np.testing.assert_array_equal(rate(allowed, on_hardware=True), on)
    for held in ({"adapt": False}, {"compensation_scale": 0.99}, {"field_scale": 0.1}, {"mode": "known"}):
        np.testing.assert_array_equal(rate(gains, **held), np.zeros(8))


def test_forgetting_settings_are_checked():
    P = tuple(np.asarray(NOMINAL_SCALE) ** 2)
    with pytest.raises(ValueError, match="forgetting_rate: needs 8"):
        AdaptationGains(gain=P, forgetting_rate=(0.1,) * 7)
    with pytest.raises(ValueError, match="every rate must be in"):
        AdaptationGains(gain=P, forgetting_rate=(0.1,) * 7 + (-0.1,))
    with pytest.raises(ValueError, match="every rate must be in"):
        AdaptationGains(gain=P, forgetting_rate=(MAX_FORGETTING_RATE * 1.01,) * 8)
    with pytest.raises(ValueError, match="a8 lies outside the box"):
        AdaptationGains.scaled(0.03, 10.0, box=3.0, forgetting_rate=(0.1,) * 8,
                               forgetting_target=(0.0,) * 7 + (3.1 * NOMINAL_SCALE[7],))  # fmt: skip
    ok = AdaptationGains(gain=P, forgetting_rate=(0.0,) * 8)
    assert not ok.forgets and np.array_equal(ok.forgetting_weights, np.zeros(8))
    assert not AdaptationGains(gain=P).forgets
