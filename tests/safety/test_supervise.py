"""Safety supervisor (``exoffc_core.safety.supervise``): each rule with its fault injected, a fuzz test,
batch = rows."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from exoffc_core.errors import InvalidParameter
from exoffc_core.safety.supervise import (
    ARM_RAMP_S,
    LATCHING,
    REPORTED,
    Fault,
    SafetyLimits,
    SupervisorState,
    arm,
    disarm,
    reset,
    set_limits,
    supervise,
)

T = 0.001
LIM = SafetyLimits()
Q_MID = np.array([np.pi, 0.6])  # thigh hanging down, knee flexed 34°: far from every limit
QD0 = np.zeros(2)
CMD = np.array([30.0, -12.0])
LATCHING_BITS = sum(int(f) for f in LATCHING)


def running(last_tau=CMD) -> SupervisorState:
    """Armed long ago (ramp done), last torque ``last_tau``: the rate limit does not bind for CMD."""
    return SupervisorState(armed=True, arm_time=-10.0, last_tau=np.array(last_tau, dtype=float))


def tick(state, tau_cmd=CMD, t=1.0, q=Q_MID, qd=QD0, t_valid=None, limits=LIM, period=T, **flags):
    return supervise(q, qd, tau_cmd, t, t if t_valid is None else t_valid, state, limits, period, **flags)


def test_within_every_limit_the_command_passes_unchanged_and_adaptation_runs():
    v = tick(running())
    np.testing.assert_array_equal(v.tau, CMD)
    assert v.faults == Fault.NONE and v.latched == Fault.NONE and v.events == ()
    assert not v.saturated and v.adapt_allowed and v.ramp == 1.0
    assert v.state.armed and np.array_equal(v.state.last_tau, CMD)
    assert not v.tau.flags.writeable


def test_defaults_are_the_documented_ranges():
    np.testing.assert_allclose(np.degrees(LIM.q_min), [100.0, 0.0])
    np.testing.assert_allclose(np.degrees(LIM.q_max), [260.0, 110.0])
    assert LIM.rom_margin == pytest.approx(math.radians(5.0))


# --- faults that latch: non-finite values, watchdog, stops -------------------------------------------------------


@pytest.mark.parametrize(
    ("where", "joint", "value", "fault"),
    [
        ("q", 0, np.nan, Fault.NONFINITE_STATE),
        ("q", 1, np.inf, Fault.NONFINITE_STATE),
        ("qd", 0, -np.inf, Fault.NONFINITE_STATE),
        ("qd", 1, np.nan, Fault.NONFINITE_STATE),
        ("tau_cmd", 0, np.inf, Fault.NONFINITE_COMMAND),
        ("tau_cmd", 1, np.nan, Fault.NONFINITE_COMMAND),
    ],
)
def test_non_finite_value_gives_zero_torque_and_latches(where, joint, value, fault):
    x = {"q": Q_MID.copy(), "qd": QD0.copy(), "tau_cmd": CMD.copy()}
    x[where][joint] = value
    v = tick(running(), **x)
    np.testing.assert_array_equal(v.tau, [0.0, 0.0])
    assert v.faults & fault and v.latched & fault and not v.state.armed and not v.adapt_allowed
    (event,) = v.events
    assert event.cause == fault and event.joint == joint and event.time == 1.0
    assert repr(event.value) == repr(value)
    later = tick(v.state, t=1.001)  # good values again: still zero, no second log record
    np.testing.assert_array_equal(later.tau, [0.0, 0.0])
    assert later.latched & fault and later.events == ()


@pytest.mark.parametrize(("period", "timeout"), [(0.001, 0.010), (0.002, 0.010), (0.005, 0.015), (0.010, 0.030)])
def test_watchdog_fires_just_past_max_of_3_periods_and_10_ms(period, timeout):
    assert LIM.watchdog_timeout(period) == pytest.approx(timeout)
    boundary = LIM.watchdog_timeout(period)
    on = tick(running(), t=boundary, t_valid=0.0, period=period)
    assert on.faults == Fault.NONE and np.array_equal(on.tau, CMD), "exactly the timeout is not stale"
    past = tick(running(), t=np.nextafter(boundary, np.inf), t_valid=0.0, period=period)
    np.testing.assert_array_equal(past.tau, [0.0, 0.0])
    assert past.faults == Fault.WATCHDOG and past.latched == Fault.WATCHDOG
    (event,) = past.events
    assert event.cause == Fault.WATCHDOG and event.joint is None and event.limit == boundary
    fresh_again = tick(past.state, t=boundary + 0.001)
    assert fresh_again.latched == Fault.WATCHDOG and not fresh_again.tau.any()


def test_a_raised_watchdog_floor_fires_just_past_it():
    limits = LIM.replace(watchdog_min_s=0.2)
    assert limits.watchdog_timeout(0.001) == 0.2 and limits.watchdog_timeout(0.1) == pytest.approx(0.3)
    assert tick(running(), t=1.2, t_valid=1.0, limits=limits).faults == Fault.NONE
    past = tick(running(), t=np.nextafter(1.2, np.inf) + 1e-12, t_valid=1.0, limits=limits)
    assert past.faults == Fault.WATCHDOG and not past.tau.any()


def test_a_late_state_is_stale_zero_torque_unlatched_and_lost_only_past_the_declared_gap():
    """Stale versus lost: past the watchdog time (10 ms) the torque is zero at once, nothing latches and the leg
    stays armed; only past ``lost_after`` (a device's declared state gap, here 0.1 s) does WATCHDOG latch."""
    lost = 0.1
    boundary = LIM.watchdog_timeout(T)
    on = tick(running(), t=boundary, t_valid=0.0, lost_after=lost)
    assert on.faults == Fault.NONE and np.array_equal(on.tau, CMD)
    stale = tick(running(), t=np.nextafter(boundary, np.inf), t_valid=0.0, lost_after=lost)
    np.testing.assert_array_equal(stale.tau, [0.0, 0.0])
    assert stale.faults == Fault.STALE and stale.latched == Fault.NONE and stale.state.armed
    assert stale.saturated and not stale.adapt_allowed, "a late state does not adapt"
    (event,) = stale.events
    assert event.cause == Fault.STALE and event.limit == boundary and event.value > boundary
    # Still late at the declared gap: zero torque, no new event, nothing latched.
    at_gap = tick(stale.state, t=lost, t_valid=0.0, lost_after=lost)
    assert at_gap.faults == Fault.STALE and at_gap.events == () and at_gap.latched == Fault.NONE
    assert not at_gap.tau.any()
    # A fresh state: torque comes back through the rate limit, from the zero sent while stale.
    fresh = tick(at_gap.state, t=lost + T, lost_after=lost)
    assert fresh.faults & Fault.RATE_LIMIT and not fresh.latched and fresh.state.armed
    np.testing.assert_allclose(np.abs(fresh.tau), np.minimum(np.abs(CMD), np.array(LIM.torque_rate_limit) * T))
    # Past the declared gap: lost, latched.
    past = tick(stale.state, t=np.nextafter(lost, np.inf), t_valid=0.0, lost_after=lost)
    assert past.latched == Fault.WATCHDOG and not past.tau.any() and not past.state.armed
    (event,) = past.events
    assert event.cause == Fault.WATCHDOG and event.limit == lost
    # A declared gap below the watchdog time changes nothing: the link is lost at the watchdog time.
    tight = tick(running(), t=np.nextafter(boundary, np.inf), t_valid=0.0, lost_after=0.0)
    assert tight.latched == Fault.WATCHDOG


def test_a_disarmed_leg_with_a_late_state_reports_nothing():
    v = tick(SupervisorState.initial(), t=0.05, t_valid=0.0, lost_after=0.1)
    assert v.faults == Fault.NONE and v.latched == Fault.NONE and not v.tau.any()


@pytest.mark.parametrize(("t", "t_valid"), [(np.nan, 1.0), (1.0, np.nan), (np.inf, np.inf), (1.0, -np.inf)])
def test_watchdog_fails_closed_on_a_non_finite_time(t, t_valid):
    v = tick(running(), t=t, t_valid=t_valid)
    assert v.latched & Fault.WATCHDOG and not v.tau.any()


@pytest.mark.parametrize(
    ("flag", "fault"),
    [("stop_requested", Fault.STOP), ("device_stop", Fault.DEVICE_STOP), ("device_fault", Fault.DEVICE_FAULT)],
)
def test_stop_latches_until_reset_then_arm_ramps_torque_in_over_half_a_second(flag, fault):
    v = tick(running(last_tau=[80.0, 50.0]), **{flag: True})
    np.testing.assert_array_equal(v.tau, [0.0, 0.0])  # at once: the rate limit does not slow a stop
    assert v.latched == fault and not v.state.armed and v.events[0].cause == fault
    state, t = v.state, 1.0
    for _ in range(3):  # the request has gone; the stop holds
        t += T
        v = tick(state, t=t)
        state = v.state
        assert not v.tau.any() and v.latched == fault
    refused = arm(state, t)
    assert not refused.accepted and fault.name in refused.reason and refused.state is state
    state = reset(state)
    assert state.latched == Fault.NONE and not state.armed
    t += T
    v = tick(state, t=t)
    assert not v.tau.any() and v.faults == Fault.NONE, "reset alone does not restart"
    t_arm = t
    armed = arm(v.state, t_arm)
    assert armed.accepted
    state, taus, ramps, adapt = armed.state, {}, [], []
    for k in range(1, 601):
        v = tick(state, t=t_arm + k * T)
        state = v.state
        taus[k] = v.tau
        ramps.append(v.ramp)
        adapt.append(v.adapt_allowed)
        assert not v.saturated, "the ramp's slope is far below the rate limit"
    np.testing.assert_allclose(taus[250], 0.5 * CMD, rtol=1e-9)
    np.testing.assert_allclose(taus[100], 0.2 * CMD, rtol=1e-9)
    np.testing.assert_array_equal(taus[600], CMD)
    assert np.all(np.diff(ramps) >= 0.0)
    k_full = next(k for k, r in enumerate(ramps, start=1) if r >= 1.0)
    assert k_full * T == pytest.approx(ARM_RAMP_S, abs=1.5 * T)
    assert not any(adapt[: k_full - 1]) and all(adapt[k_full - 1 :]), "adaptation held while ramping"


def test_arming_again_while_armed_keeps_the_ramp():
    state = arm(SupervisorState(), 0.0).state
    again = arm(state, 0.4)
    assert again.accepted and again.state.arm_time == 0.0


def test_disarm_gives_zero_torque_without_a_fault_and_arm_restores_it():
    state = disarm(running())
    v = tick(state)
    assert not v.tau.any() and v.faults == Fault.NONE and v.latched == Fault.NONE and not v.adapt_allowed
    assert arm(v.state, 1.0).accepted


# --- range of motion and velocity ---------------------------------------------------------------------------------


@pytest.mark.parametrize("joint", [0, 1])
@pytest.mark.parametrize("side", ["low", "high"])
def test_near_a_joint_limit_only_that_joints_outward_torque_is_removed(joint, side):
    q = Q_MID.copy()
    outward = -1.0 if side == "low" else 1.0
    q[joint] = LIM.q_min[joint] + 0.5 * LIM.rom_margin if side == "low" else LIM.q_max[joint] - 0.5 * LIM.rom_margin
    cmd = CMD.copy()
    cmd[joint] = 20.0 * outward
    v = tick(running(last_tau=cmd), q=q, tau_cmd=cmd)
    assert v.tau[joint] == 0.0 and v.tau[1 - joint] == cmd[1 - joint]
    assert v.faults == Fault.ROM_NEAR and v.latched == Fault.NONE and v.saturated and not v.adapt_allowed
    (event,) = v.events
    assert event.joint == joint and event.value == q[joint]
    cmd[joint] = -20.0 * outward  # inward: kept
    inward = tick(running(last_tau=cmd), q=q, tau_cmd=cmd)
    np.testing.assert_array_equal(inward.tau, cmd)
    assert inward.faults == Fault.NONE


def test_outward_torque_in_the_band_goes_at_once_not_at_the_rate_limit():
    q = np.array([np.pi, LIM.q_min[1] + 0.5 * LIM.rom_margin])
    v = tick(running(last_tau=[0.0, -40.0]), q=q, tau_cmd=[0.0, 5.0])
    assert v.tau[1] == 0.0 and v.faults & Fault.ROM_NEAR  # not −40 + 2 = −38 (still pushing out)


@pytest.mark.parametrize(("joint", "side"), [(0, "low"), (0, "high"), (1, "low"), (1, "high")])
def test_past_a_joint_limit_is_a_latched_protective_stop(joint, side):
    q = Q_MID.copy()
    lim = LIM.q_min[joint] if side == "low" else LIM.q_max[joint]
    q[joint] = np.nextafter(lim, -np.inf if side == "low" else np.inf)
    v = tick(running(), q=q)
    np.testing.assert_array_equal(v.tau, [0.0, 0.0])
    assert v.faults == Fault.ROM_PAST and v.latched == Fault.ROM_PAST and not v.state.armed
    (event,) = v.events
    assert (event.joint, event.value, event.limit) == (joint, q[joint], lim)
    back = tick(v.state, t=1.001)
    assert not back.tau.any() and back.latched == Fault.ROM_PAST
    q[joint] = lim  # on the limit: in range (inside the band)
    assert not tick(running(), q=q).latched


@pytest.mark.parametrize("joint", [0, 1])
def test_joint_velocity_over_its_limit_latches_zero_torque(joint):
    qd = QD0.copy()
    qd[joint] = -LIM.velocity_limit[joint]
    assert tick(running(), qd=qd).faults == Fault.NONE, "at the limit is allowed"
    qd[joint] = -np.nextafter(LIM.velocity_limit[joint], np.inf)
    v = tick(running(), qd=qd)
    assert not v.tau.any() and v.latched == Fault.VELOCITY and v.events[0].joint == joint


def test_a_protective_stop_is_not_checked_while_disarmed():
    q = np.array([np.pi, -0.1])  # hyperextended while the operator positions the leg
    v = tick(disarm(running()), q=q)
    assert v.latched == Fault.NONE and not v.tau.any()


# --- torque and torque-rate limits --------------------------------------------------------------------------------


def test_torque_limit_clips_and_says_so():
    cmd = np.array([150.0, -120.0])
    v = tick(running(last_tau=[100.0, -100.0]), tau_cmd=cmd)
    np.testing.assert_array_equal(v.tau, [100.0, -100.0])
    assert v.faults == Fault.TORQUE_LIMIT and v.saturated and not v.adapt_allowed and v.latched == Fault.NONE
    assert [(e.joint, e.value, e.limit) for e in v.events] == [(0, 150.0, 100.0), (1, -120.0, 100.0)]
    held = tick(v.state, tau_cmd=cmd, t=1.001)
    assert held.faults == Fault.TORQUE_LIMIT and held.events == (), "logged when it rises, not every tick"
    within = tick(held.state, tau_cmd=[99.0, -99.0], t=1.002)
    assert within.faults == Fault.NONE and within.adapt_allowed, "a limit engaged does not latch"


def test_rate_limit_bounds_the_step_per_tick_and_says_so():
    state, t = running(last_tau=[0.0, 0.0]), 1.0
    step = np.array(LIM.torque_rate_limit) * T
    v = tick(state, tau_cmd=[10.0, 10.0], t=t)
    np.testing.assert_allclose(v.tau, np.minimum(step, 10.0))
    assert v.faults == Fault.RATE_LIMIT and v.saturated and not v.adapt_allowed
    for _ in range(10):
        t += T
        prev = v.tau
        v = tick(v.state, tau_cmd=[10.0, 10.0], t=t)
        assert np.all(np.abs(v.tau - prev) <= step * (1 + 1e-12))
    np.testing.assert_array_equal(v.tau, [10.0, 10.0])
    assert v.faults == Fault.NONE


# --- changing the limits ------------------------------------------------------------------------------------------

RAISED = {
    "torque_limit": (120.0, 100.0),
    "torque_rate_limit": (12000.0, 4000.0),
    "q_min": (math.radians(90.0), 0.0),
    "q_max": (math.radians(260.0), math.radians(120.0)),
    "rom_margin": math.radians(3.0),
    "velocity_limit": (6.0, 11.0),
    "watchdog_min_s": 0.05,
}
LOWERED = {
    "torque_limit": (80.0, 100.0),
    "torque_rate_limit": (8000.0, 4000.0),
    "q_min": (math.radians(110.0), 0.0),
    "q_max": (math.radians(260.0), math.radians(100.0)),
    "rom_margin": math.radians(8.0),
    "velocity_limit": (5.0, 10.0),
    "watchdog_min_s": 0.005,
}


@pytest.mark.parametrize("name", list(RAISED))
def test_raising_a_limit_while_armed_is_refused_and_accepted_when_disarmed(name):
    new = LIM.replace(**{name: RAISED[name]})
    assert LIM.raises_any(new) and not new.raises_any(LIM)
    refused = set_limits(running(), LIM, new)
    assert not refused.accepted and refused.limits is LIM and name in refused.reason
    assert set_limits(disarm(running()), LIM, new).accepted


@pytest.mark.parametrize("name", list(LOWERED))
def test_lowering_a_limit_applies_at_once_even_while_armed(name):
    new = LIM.replace(**{name: LOWERED[name]})
    assert not LIM.raises_any(new)
    change = set_limits(running(), LIM, new)
    assert change.accepted and change.limits is new


def test_a_lowered_torque_limit_holds_from_the_next_tick():
    new = set_limits(running(), LIM, LIM.replace(torque_limit=(50.0, 100.0))).limits
    v = tick(running(last_tau=[100.0, -12.0]), tau_cmd=[100.0, -12.0], limits=new)
    np.testing.assert_array_equal(v.tau, [50.0, -12.0])  # a 50 N·m drop, more than one rate step: a reduction
    assert v.faults == Fault.TORQUE_LIMIT


def test_a_same_limits_change_raises_nothing():
    assert not LIM.raises_any(SafetyLimits()) and set_limits(running(), LIM, SafetyLimits()).accepted


# --- adaptation ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "case",
    ["faulted", "disarmed", "torque_saturated", "rate_saturated", "rom_near", "ramping"],
)
def test_adaptation_is_held(case):
    state, kw = running(), {}
    if case == "faulted":
        state = dataclasses.replace(state, latched=Fault.WATCHDOG, armed=False)
    elif case == "disarmed":
        state = disarm(state)
    elif case == "torque_saturated":
        state, kw = running(last_tau=[100.0, -12.0]), {"tau_cmd": [130.0, -12.0]}
    elif case == "rate_saturated":
        state = running(last_tau=[0.0, 0.0])
    elif case == "rom_near":
        kw = {"q": [np.pi, LIM.q_min[1] + 0.01]}
    elif case == "ramping":
        state = dataclasses.replace(state, arm_time=1.0 - 0.3)
    v = tick(state, **kw)
    assert not v.adapt_allowed


# --- validation and copies ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"torque_limit": (-1.0, 100.0)}, "torque_limit"),
        ({"torque_rate_limit": (5000.0, 0.0)}, "torque_rate_limit"),
        ({"velocity_limit": (np.nan, 8.0)}, "velocity_limit"),
        ({"torque_limit": (np.inf, 100.0)}, "torque_limit"),
        ({"q_min": (4.6, 0.1)}, "q_min"),
        ({"rom_margin": 0.0}, "rom_margin"),
        ({"rom_margin": 1.0}, "rom_margin"),
        ({"q_min": (1.7, -0.1)}, "q_min"),
        ({"torque_limits": (1.0, 1.0)}, "torque_limits"),
        ({"watchdog_min_s": 0.001}, "watchdog_min_s"),
        ({"watchdog_min_s": 1.0}, "watchdog_min_s"),
    ],
)
def test_bad_limits_raise_naming_the_field(change, field):
    with pytest.raises(InvalidParameter, match=field):
        LIM.replace(**change)


def test_limits_are_frozen():
    with pytest.raises(ValidationError, match="frozen"):
        LIM.torque_limit = (1.0, 1.0)  # type: ignore[misc]


def test_state_copies_its_inputs_and_refuses_non_finite_torque():
    last = np.array([1.0, 2.0])
    s = SupervisorState(last_tau=last)
    last[0] = 99.0
    assert s.last_tau[0] == 1.0 and not s.last_tau.flags.writeable
    with pytest.raises(InvalidParameter, match="last_tau"):
        SupervisorState(last_tau=[np.nan, 0.0])
    with pytest.raises(InvalidParameter, match="arm_time"):
        SupervisorState(arm_time=np.inf)


def test_reset_clears_every_latch_and_stays_disarmed():
    s = reset(SupervisorState(armed=True, latched=Fault.STOP | Fault.VELOCITY))
    assert s.latched == Fault.NONE and not s.armed


# --- fuzz and batch -----------------------------------------------------------------------------------------------

wild = st.floats(allow_nan=True, allow_infinity=True)  # any float: NaN, ±inf, ±1e308


def _value(usual: st.SearchStrategy[float], beyond: st.SearchStrategy[float]) -> st.SearchStrategy[float]:
    # Mostly usual values, so that armed legs with torque get drawn too; then past the limits; then any float.
    return st.integers(0, 7).flatmap(lambda i: usual if i < 6 else beyond if i == 6 else wild)


def _rarely() -> st.SearchStrategy[bool]:
    return st.integers(0, 15).map(lambda i: i == 0)


leg_inputs = st.fixed_dictionaries(
    {
        "q": st.tuples(
            _value(st.floats(1.8, 4.5), st.floats(1.0, 5.5)), _value(st.floats(0.04, 1.9), st.floats(-0.5, 2.5))
        ),
        "qd": st.tuples(
            _value(st.floats(-0.5, 0.5), st.floats(-25.0, 25.0)), _value(st.floats(-0.5, 0.5), st.floats(-25.0, 25.0))
        ),
        "tau_cmd": st.tuples(
            _value(st.floats(-100.0, 100.0), st.floats(-1e3, 1e3)),
            _value(st.floats(-100.0, 100.0), st.floats(-1e3, 1e3)),
        ),
        "armed": _rarely().map(lambda b: not b),
        "arm_time": st.floats(-1.0, 2.0),
        "latched": st.integers(0, 3).flatmap(lambda i: st.integers(1, 2 ** len(Fault) - 1) if i == 0 else st.just(0)),
        "last_tau_is_cmd": st.booleans(),
        "last_faults": st.integers(0, 2 ** len(Fault) - 1),
        "last_tau_fraction": st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
        "t": st.floats(0.0, 2.0),
        "age": _value(st.floats(0.0, 0.019), st.floats(0.0, 0.1)),
        "stop_requested": _rarely(),
        "device_stop": _rarely(),
        "device_fault": _rarely(),
    }
)
limit_sets = st.builds(
    SafetyLimits,
    torque_limit=st.tuples(st.floats(1.0, 200.0), st.floats(1.0, 200.0)),
    torque_rate_limit=st.tuples(st.floats(10.0, 1e4), st.floats(10.0, 1e4)),
    rom_margin=st.floats(0.01, 0.3),
    velocity_limit=st.tuples(st.floats(0.5, 20.0), st.floats(0.5, 20.0)),
)
periods = st.floats(1e-4, 0.02)


def _run(leg: dict, limits: SafetyLimits, period: float):
    lim = np.array(limits.torque_limit)
    last_tau = np.array(leg["last_tau_fraction"]) * lim
    if leg["last_tau_is_cmd"]:  # the torque a steady command left: the rate limit does not bind
        cmd = np.asarray(leg["tau_cmd"], dtype=float)
        last_tau = np.where(np.isfinite(cmd), np.clip(np.nan_to_num(cmd), -lim, lim), last_tau)
    state = SupervisorState(leg["armed"], leg["arm_time"], Fault(leg["latched"]), last_tau, Fault(leg["last_faults"]))
    t_valid = leg["t"] - leg["age"] if math.isfinite(leg["age"]) else leg["age"]
    flags = {k: leg[k] for k in ("stop_requested", "device_stop", "device_fault")}
    return state, supervise(leg["q"], leg["qd"], leg["tau_cmd"], leg["t"], t_valid, state, limits, period, **flags)


@settings(max_examples=600, deadline=None)
@given(leg=leg_inputs, limits=limit_sets, period=periods)
def test_fuzz_the_torque_is_finite_limited_zero_when_latched_and_rate_limited_unless_zero(leg, limits, period):
    state, v = _run(leg, limits, period)
    tau, last = v.tau, state.last_tau
    lim, step = np.array(limits.torque_limit), np.array(limits.torque_rate_limit) * period
    assert tau.shape == (2,) and np.all(np.isfinite(tau))
    assert np.all(np.abs(tau) <= lim)
    if v.latched & LATCHING_BITS or not state.armed:
        assert not tau.any()
    assert v.latched & int(state.latched) == int(state.latched), "a latch never clears by itself"
    assert np.all((tau == 0.0) | (np.abs(tau - last) <= step + 1e-12 * (np.abs(last) + step)))
    q = np.array(leg["q"])
    low, high = q < np.array(limits.q_min) + limits.rom_margin, q > np.array(limits.q_max) - limits.rom_margin
    assert not np.any((low & (tau < 0)) | (high & (tau > 0))), "never outward near a limit"
    assert v.saturated == bool(v.faults & sum(int(f) for f in REPORTED))
    changed = not np.array_equal(tau, np.asarray(leg["tau_cmd"], dtype=float))
    assert not changed or v.faults != Fault.NONE or v.ramp < 1.0 or not state.armed, "never silent"
    if v.adapt_allowed:
        assert v.faults == Fault.NONE and not changed


def _event_key(e):
    return (repr(e.time), e.cause, e.joint, repr(e.value), repr(e.limit), e.quantity)


@settings(max_examples=200, deadline=None)
@given(legs=st.lists(leg_inputs, min_size=1, max_size=6), limits=limit_sets, period=periods)
def test_a_batch_equals_its_rows_one_by_one_exactly(legs, limits, period):
    rows = [_run(leg, limits, period) for leg in legs]

    def col(k):
        return np.array([leg[k] for leg in legs])

    state = SupervisorState(
        armed=col("armed"),
        arm_time=col("arm_time"),
        latched=col("latched"),
        last_tau=np.stack([s.last_tau for s, _ in rows]),
        last_faults=col("last_faults"),
    )
    ages = col("age")
    t_valid = np.where(np.isfinite(ages), col("t") - np.where(np.isfinite(ages), ages, 0.0), ages)
    flags = {k: col(k) for k in ("stop_requested", "device_stop", "device_fault")}
    b = supervise(col("q"), col("qd"), col("tau_cmd"), col("t"), t_valid, state, limits, period, **flags)
    assert b.tau.shape == (len(legs), 2)
    for i, (_, v) in enumerate(rows):
        assert np.array_equal(b.tau[i], v.tau)
        assert (b.faults[i], b.latched[i], b.saturated[i], b.adapt_allowed[i]) == (
            v.faults,
            v.latched,
            v.saturated,
            v.adapt_allowed,
        )
        assert b.ramp[i] == v.ramp
        s = b.state
        assert (s.armed[i], s.arm_time[i], s.latched[i], s.last_faults[i]) == (
            v.state.armed,
            v.state.arm_time,
            v.state.latched,
            v.state.last_faults,
        )
        assert np.array_equal(s.last_tau[i], v.state.last_tau)
        assert [_event_key(e) for e in b.events if e.leg == (i,)] == [_event_key(e) for e in v.events]
    assert all(e.leg != () for e in b.events)


def test_batch_transitions_apply_to_every_leg():
    state = SupervisorState.initial((3,))
    armed = arm(state, 2.0)
    assert armed.accepted and armed.state.armed.tolist() == [True] * 3 and armed.state.arm_time.tolist() == [2.0] * 3
    one_latched = dataclasses.replace(state, latched=np.array([0, int(Fault.STOP), 0]))
    refused = arm(one_latched, 2.0)
    assert not refused.accepted and "STOP" in refused.reason
    assert reset(one_latched).latched.tolist() == [0, 0, 0]
    assert not set_limits(armed.state, LIM, LIM.replace(torque_limit=(120.0, 100.0))).accepted


def test_limits_compare_and_hash_by_their_fields():
    a, b, c = SafetyLimits(), SafetyLimits(), SafetyLimits(torque_limit=(50.0, 50.0))
    assert a == b and a != c and hash(a) == hash(b) and len({a, b, c}) == 2
    assert a.replace(torque_limit=(50.0, 50.0)) == c


def test_a_non_finite_measured_torque_latches_a_sensor_fault_in_its_own_leg_only():
    """``tau_measured`` NaN or ±inf (a torque sensor that cannot be read) is NONFINITE_STATE, as a NaN angle is:
    zero torque in that tick, latched, an event naming the measured torque; the other legs of a batch go on."""
    q, qd, cmd = np.tile(Q_MID, (3, 1)), np.zeros((3, 2)), np.tile(CMD, (3, 1))
    state = SupervisorState(armed=np.ones(3, bool), arm_time=np.full(3, -10.0), last_tau=np.tile(CMD, (3, 1)),
                            latched=np.zeros(3, np.int64), last_faults=np.zeros(3, np.int64))  # fmt: skip
    measured = np.array([[math.nan, 1.0], [2.0, -math.inf], [5.0, -5.0]])
    v = supervise(q, qd, cmd, 1.0, 1.0, state, LIM, T, tau_measured=measured)
    np.testing.assert_array_equal(v.tau, [[0.0, 0.0], [0.0, 0.0], CMD])
    assert [int(x) for x in v.latched] == [int(Fault.NONFINITE_STATE)] * 2 + [0]
    events = [(e.leg, e.joint, e.quantity) for e in v.events]
    assert events == [((0,), 0, "q, qd or tau_measured"), ((1,), 1, "q, qd or tau_measured")]
    assert math.isnan(v.events[0].value) and v.events[1].value == -math.inf
    one = supervise(Q_MID, QD0, CMD, 1.0, 1.0, running(), LIM, T, tau_measured=np.array([1.0, math.inf]))
    assert one.latched == Fault.NONFINITE_STATE and np.all(one.tau == 0.0)
    assert tick(running(), tau_measured=np.array([1e9, -1e9])).latched == Fault.IMPLAUSIBLE_STATE, "absurd, not NaN"


@pytest.mark.parametrize("joint", [0, 1])
def test_a_measured_torque_beyond_twice_the_limit_is_implausible_and_latches_naming_it(joint):
    """Absurd, not only non-finite: the drive applies at most the limit the host commands, so a finite reading above
    twice it is no working sensor's (IMPLAUSIBLE_STATE, latched, zero torque in that tick, armed or not); at twice
    the limit it is still taken."""
    bound = 2.0 * LIM.torque_limit[joint]
    at = np.zeros(2)
    at[joint] = -bound
    assert tick(running(), tau_measured=at).latched == Fault.NONE
    past = at.copy()
    past[joint] = np.nextafter(-bound, -np.inf)
    v = tick(running(), tau_measured=past)
    assert v.latched == Fault.IMPLAUSIBLE_STATE and not v.tau.any() and not v.state.armed
    (event,) = v.events
    assert (event.cause, event.joint, event.quantity) == (Fault.IMPLAUSIBLE_STATE, joint, "tau_measured [N·m]")
    assert event.value == past[joint] and event.limit == bound
    disarmed = tick(SupervisorState.initial(), tau_measured=past)
    assert disarmed.latched == Fault.IMPLAUSIBLE_STATE, "a sensor fault latches armed or not"


def test_a_joint_with_a_nan_rate_and_an_implausible_torque_gets_both_events_each_with_its_own_value():
    """The implausible torque's event reads tau_measured itself; the non-finite event still names the NaN rate."""
    v = tick(running(), qd=np.array([math.nan, 0.0]), tau_measured=np.array([1e6, 0.0]))
    by_cause = {e.cause: e for e in v.events}
    assert v.latched == Fault.NONFINITE_STATE | Fault.IMPLAUSIBLE_STATE
    assert math.isnan(by_cause[Fault.NONFINITE_STATE].value) and by_cause[Fault.IMPLAUSIBLE_STATE].value == 1e6
