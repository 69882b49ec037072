"""What walking the reference at a cadence asks of the actuators (``model.reference_demand``; issue 15: "what the
actuators can give"), against an independent derivation: the foot walked in time at σ̇ = c(σ), its joint angles by
inverse kinematics, their rates by finite differences, and the torque by M q̈ + C q̇ + G of ``leg_model``."""

from __future__ import annotations

import numpy as np
import pytest

from exoffc_core.errors import InvalidParameter
from exoffc_core.model.kinematics import inverse_kinematics
from exoffc_core.model.leg_model import LegParams, inverse_dynamics, parameter_vector
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.model.reference_demand import reference_torques
from exoffc_core.model.reference_walk import walk

L1, L2 = 0.494, 0.405
A_TABLE1 = parameter_vector(LegParams())
CADENCE = 0.35
"""[cycles/s]: the ``natural`` set's 42 steps/min."""


@pytest.fixture(scope="module", params=["whole_step", "rounded"])
def path(request):
    return build_path(PathChoice(reference=request.param), L1, L2)


@pytest.fixture(scope="module")
def demand(path):
    return reference_torques(path, A_TABLE1)


def _walked_in_time(path, cadence: float, dt: float = 2e-4):
    """σ(t) by RK4 of σ̇ = f g(σ) (``model.reference_walk``) over one cycle, the torque of the joint motion that puts
    the foot there, the cycle time, and the foot's acceleration normal to its velocity."""
    sigma = walk(path, cadence, 1.05 / cadence, dt)
    sigma = sigma[sigma < path.length]  # one cycle: σ from 0 to L
    foot = np.array([path.point(x) for x in sigma])
    q = np.unwrap(inverse_kinematics(L1, L2, foot), axis=0)
    qd = np.gradient(q, dt, axis=0, edge_order=2)
    qdd = np.gradient(qd, dt, axis=0, edge_order=2)
    inner = slice(10, len(q) - 10)  # the finite differences at the ends of the record are one-sided
    theta = A_TABLE1  # inverse_dynamics takes the same parameter vector
    tau = np.array([inverse_dynamics(theta, L1, q[i], qd[i], qdd[i]) for i in range(len(q))[inner]])
    v = np.gradient(foot, dt, axis=0, edge_order=2)
    acc = np.gradient(v, dt, axis=0, edge_order=2)
    normal_acc = np.abs(v[:, 0] * acc[:, 1] - v[:, 1] * acc[:, 0]) / np.linalg.norm(v, axis=1)  # |a × v| / |v|
    return sigma[inner], tau, len(sigma) * dt, normal_acc[inner]


def test_the_torques_match_walking_the_path_in_time(path, demand, record_property):
    sigma, tau_walked, cycle, normal_acc = _walked_in_time(path, CADENCE)
    assert cycle == pytest.approx(1.0 / CADENCE, rel=1e-3), "the profile takes one cycle in 1/f"
    peak_walked = np.max(np.abs(tau_walked), axis=0)
    peak = np.array(demand.peak(CADENCE))
    record_property("peak_Nm", {"analytic": peak.round(2).tolist(), "walked": peak_walked.round(2).tolist()})
    np.testing.assert_allclose(peak, peak_walked, rtol=0.01)
    # Sample by sample: the analytic torque at the walked σ(t) (every 10th), within 1 % of the hip's peak.
    at = reference_torques(path, A_TABLE1, sigma[::10]).torque(CADENCE)
    assert np.max(np.abs(at - tau_walked[::10])) <= 0.01 * peak[0]
    # The foot's acceleration normal to its path, c² κ (8.4 m/s² at most on the whole step at 42 steps/min).
    assert CADENCE**2 * np.max(demand.centripetal) == pytest.approx(np.max(normal_acc), rel=0.01)


def test_the_inertial_torque_scales_with_the_cadence_squared_and_gravity_does_not(path, demand):
    slow, fast = 0.3, 0.6
    _, tau_slow, _, _ = _walked_in_time(path, slow, dt=4e-4)
    _, tau_fast, _, _ = _walked_in_time(path, fast, dt=2e-4)
    # The walked peaks, two cadences apart, against τ = f² I + G of the one analytic pass.
    np.testing.assert_allclose(np.max(np.abs(tau_slow), axis=0), demand.peak(slow), rtol=0.01)
    np.testing.assert_allclose(np.max(np.abs(tau_fast), axis=0), demand.peak(fast), rtol=0.01)
    # At rest the reference asks only gravity: the leg's weight at each pose (hip peak ≈ 25 N·m for Table 1).
    np.testing.assert_array_equal(demand.torque(0.0), demand.gravity)
    assert 10.0 < np.max(np.abs(demand.gravity[:, 0])) < 40.0


def test_the_highest_cadence_within_a_limit_meets_it_exactly(demand, record_property):
    f = demand.highest_cadence(100.0)
    record_property("highest_steps_per_min_within_100Nm", round(120.0 * f, 1))
    assert max(demand.peak(f)) == pytest.approx(100.0, rel=1e-9)
    assert max(demand.peak(1.001 * f)) > 100.0
    assert demand.highest_cadence(80.0) < f
    # Per joint: the hip binds here, so a knee limit of its own peak at f leaves f; a lower knee limit lowers it.
    knee_at_f = demand.peak(f)[1]
    assert demand.highest_cadence((100.0, knee_at_f)) == pytest.approx(f, rel=1e-9)
    assert demand.highest_cadence((100.0, 0.9 * knee_at_f)) < f
    assert demand.highest_cadence(float(np.max(np.abs(demand.gravity)))) == 0.0, "gravity alone uses the limit"
    with pytest.raises(InvalidParameter):
        demand.highest_cadence(float("nan"))


def test_bad_input_is_refused(path):
    with pytest.raises(InvalidParameter, match="8 finite"):
        reference_torques(path, np.full(8, np.nan))
    with pytest.raises(InvalidParameter, match="path points"):
        reference_torques(path, A_TABLE1, np.array([0.1, np.inf]))


def test_the_whole_step_has_little_room_above_the_natural_cadence():
    """The finding (docs/path.md §What the cadence asks): at 42 steps/min the whole step's own reference already
    asks about three quarters of the 100 N·m limit at the hip, at its heel-strike turn; the rounded one half as much."""
    whole = reference_torques(build_path(PathChoice(reference="whole_step"), L1, L2), A_TABLE1)
    rounded = reference_torques(build_path(PathChoice(reference="rounded"), L1, L2), A_TABLE1)
    hip_whole = whole.peak(CADENCE)[0]
    assert 65.0 < hip_whole < 85.0, hip_whole
    at = int(np.argmax(np.abs(whole.torque(CADENCE)[:, 0])))
    assert min(whole.gait_phase[at], 1.0 - whole.gait_phase[at]) < 0.03, "at the heel-strike turn"
    assert rounded.peak(CADENCE)[0] < 0.5 * hip_whole
    assert 45.0 < 120.0 * whole.highest_cadence(100.0) < 50.0
    assert 65.0 < 120.0 * rounded.highest_cadence(100.0) < 75.0
