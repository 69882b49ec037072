"""The two simulation kinds and the sampled controller's guards."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from exoffc_core import (
    AdaptiveFFC,
    FieldGains,
    GainSetNotAllowed,
    LegModel,
    simulate_continuous,
    simulate_sampled,
)
from exoffc_core.safety.supervise import SafetyLimits
from exoffc_core.sim.plant_kernels import joint_acceleration, rk4_period


def test_scalar_plant_matches_leg_model(leg):
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, qd, tau = rng.normal(size=2), 3 * rng.normal(size=2), 30 * rng.normal(size=2)
        got = np.array(joint_acceleration(tuple(leg.theta), leg.l1, *q, *qd, *tau))
        np.testing.assert_allclose(got, leg.forward_dynamics(q, qd, tau), rtol=1e-12, atol=1e-12)


def test_rk4_substeps_match_a_tight_reference_integration(leg):
    """Zero-order-hold torque over 1 ms, 4 RK4 substeps: within 1e-9 rad of DOP853 at rtol 1e-12."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = np.array([np.pi + rng.uniform(-0.5, 0.5), rng.uniform(0.2, 1.2)])
        qd = rng.normal(size=2) * 4.0
        tau = rng.normal(size=2) * 60.0
        y = rk4_period(tuple(leg.theta), leg.l1, *q, *qd, *tau, 0.001, 4)
        qn, qdn = np.array(y[:2]), np.array(y[2:])
        ref = solve_ivp(
            lambda t, y, tau=tau: np.concatenate([y[2:], leg.forward_dynamics(y[:2], y[2:], tau)]),
            (0.0, 0.001), np.concatenate([q, qd]), method="DOP853", rtol=1e-12, atol=1e-14,
        )  # fmt: skip
        np.testing.assert_allclose(qn, ref.y[:2, -1], atol=1e-9)
        np.testing.assert_allclose(qdn, ref.y[2:, -1], atol=1e-7)


@pytest.mark.slow
def test_sampled_and_continuous_agree_for_soft_gains(leg, path):
    """The two kinds simulate the same closed loop: for the default (soft) gains they agree closely. The
    continuous kind has no supervisor: its torque-rate limit, which engages in the first 4 ms of the
    sampled run from rest (0 → 24 N·m), is opened here, and no limit engages."""
    q0 = np.radians([175.0, 25.0])
    open_rate = SafetyLimits(torque_rate_limit=(1e7, 1e7))
    sampled = simulate_sampled(leg, path, FieldGains(), q0, 2.0, mode="known", rate_hz=2000.0, safety_limits=open_rate)
    np.testing.assert_array_equal(sampled.tau, sampled.tau_cmd)
    assert sampled.fault is None
    cont = simulate_continuous(
        leg, path, FieldGains(), q0, 2.0, mode="known", rtol=1e-8, atol=1e-10, output_rate_hz=100
    )
    qs = np.array([sampled.q[np.argmin(np.abs(sampled.t - t))] for t in cont.t])
    assert np.max(np.abs(qs - cont.q)) < 2e-3


def test_patient_torque_enters_both_kinds(leg, path):
    """A patient torque (t, q, q̇) → τ changes the motion: a strong knee extensor straightens the knee."""
    q0 = np.radians([180.0, 30.0])

    def extensor(t, q, qd):
        return np.array([0.0, -40.0])

    for sim in (simulate_sampled, simulate_continuous):
        free = sim(leg, path, FieldGains(), q0, 0.3, mode="known")
        pushed = sim(leg, path, FieldGains(), q0, 0.3, mode="known", patient_torque=extensor)
        assert pushed.q[-1, 1] < free.q[-1, 1] - np.radians(2.0)


def test_a_zero_patient_torque_runs_tick_by_tick_to_the_same_numbers(leg, path):
    """A patient torque makes the compiled ticks run one per call, the leg integrated per substep in Python; with
    a patient torque of zero that gives the same run bit for bit as all ticks in one call, through the faults that
    rise on the way (a 20 N·m limit engages and lets go, over 900 ticks limited: the call stops at each rise to log
    its events, and resumes)."""
    q0 = np.radians([180.0, 2.0])
    limits = SafetyLimits(torque_limit=(20.0, 20.0))
    whole = simulate_sampled(leg, path, FieldGains(), q0, 1.5, safety_limits=limits)
    calls = []

    def zero(t, q, qd):
        calls.append(t)
        return np.zeros(2)

    ticked = simulate_sampled(leg, path, FieldGains(), q0, 1.5, safety_limits=limits, patient_torque=zero)
    assert len(calls) == 4 * 1501  # each tick's 4 substeps
    assert np.sum(whole.tau != whole.tau_cmd) > 900, "the torque limit engaged"
    for name in ("q", "qd", "tau", "tau_cmd", "a_hat", "foot", "F_total"):
        np.testing.assert_array_equal(getattr(ticked, name), getattr(whole, name), err_msg=name)
    np.testing.assert_array_equal(ticked.d, whole.d)
    assert ticked.fault == whole.fault


def test_sampled_loop_refuses_paper_gains(leg, path):
    with pytest.raises(GainSetNotAllowed, match="continuous"):
        simulate_sampled(leg, path, FieldGains.paper(), np.radians([170.0, 25.0]), 0.01)
    ctrl = AdaptiveFFC(path, gains=FieldGains.paper())
    with pytest.raises(GainSetNotAllowed):
        ctrl.step(np.radians([170.0, 25.0]), np.zeros(2), 0.001)


def test_torque_limit_is_reported_and_holds_adaptation(leg, path):
    ctrl = AdaptiveFFC(path, gains=FieldGains(), torque_limit=1.0)
    q, qd = np.radians([170.0, 25.0]), np.array([0.5, -0.5])
    tau = ctrl.step(q, qd, 0.001)
    assert ctrl.saturated
    assert np.max(np.abs(tau)) == pytest.approx(1.0)
    assert np.max(np.abs(ctrl.last.tau)) > 1.0  # the command before the limit is kept for the record
    np.testing.assert_array_equal(ctrl.a_hat, np.zeros(8))


def test_non_finite_state_gives_zero_torque_and_keeps_state(path):
    ctrl = AdaptiveFFC(path)
    q, qd = np.radians([170.0, 25.0]), np.array([0.3, 0.1])
    ctrl.step(q, qd, 0.001)
    a_before, s_before = ctrl.a_hat, ctrl.s
    for bad_q, bad_qd in ((np.array([np.nan, 0.4]), qd), (q, np.array([0.0, np.inf]))):
        np.testing.assert_array_equal(ctrl.step(bad_q, bad_qd, 0.001), np.zeros(2))
    np.testing.assert_array_equal(ctrl.a_hat, a_before)
    assert ctrl.s == s_before


def test_adaptation_brings_tracking_to_millimetres_where_the_field_alone_stays_near_a_centimetre(path):
    """The default set, 6 s from rest (a cycle takes 2.8 s): over the last 2 s the adaptive loop tracks to
    RMS |d| < 3 mm (docs/simulate.md: 1.9–2.2 mm from the second cycle on; 1.91 mm measured here), the
    field alone stays above 6 mm (8.6 mm steady; 9.62 mm measured), and â never leaves zero without
    adaptation. A broken or missing adaptation (â frozen, a wrong sign) fails the first bound."""
    leg = LegModel()
    q0 = np.radians([170.0, 25.0])
    adaptive = simulate_sampled(leg, path, FieldGains(), q0, 6.0)
    field_only = simulate_sampled(leg, path, FieldGains(), q0, 6.0, mode="field_only")
    late = adaptive.t >= 4.0
    assert np.count_nonzero(late) == 2001 and np.array_equal(adaptive.t, field_only.t)
    rms_adaptive = np.sqrt(np.mean(adaptive.d[late] ** 2))
    rms_field = np.sqrt(np.mean(field_only.d[late] ** 2))
    assert rms_adaptive < 3e-3, f"adaptive RMS |d| {1e3 * rms_adaptive:.2f} mm"
    assert rms_field > 6e-3, f"field-only RMS |d| {1e3 * rms_field:.2f} mm"
    assert np.all(field_only.a_hat == 0.0)
