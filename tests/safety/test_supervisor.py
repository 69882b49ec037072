"""The supervisor in the control loop: sensors → controller → supervisor → actuators, each fault injected.

Hardware faults run on ``stand_ins.HardwareStandIn`` with a fake clock (watchdog, NaN, device bits,
device limits); the simulated leg shows the same supervisor at work (ROM, saturation, fuzzed
controller output). The real UDP link is in tests/runtime/test_loop_hardware.py.
"""

from __future__ import annotations

import logging
import math
import threading

import numpy as np
import pytest
from stand_ins import HardwareStandIn

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.loop import ControlLoop
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import FLAG_DISARMED, FLAG_FAULT, column
from exoffc_core.safety.fault_log import FaultLog
from exoffc_core.safety.supervise import Fault, SafetyLimits

WATCHDOG = 0.010  # max(3 T, 10 ms) at 1 kHz


def armed_hardware(**kw) -> tuple[ControlLoop, HardwareStandIn]:
    plant = HardwareStandIn()
    loop = ControlLoop(plant, AdaptiveFFC(GaitPath.normative()), clock=plant.clock, **kw)
    assert not loop.armed and loop.status().source == "hardware", "hardware starts disarmed"
    arm = loop.submit(C.Arm())
    loop.run_for(0.6)  # through the 0.5 s arming ramp
    assert arm.result(0).accepted and loop.armed
    assert np.any(plant.sent[-1] != 0.0) and plant.enables[-1]
    return loop, plant


def test_the_host_watchdog_zeroes_torque_on_the_first_tick_past_10_ms_and_latches():
    loop, plant = armed_hardware()
    plant.silent = True  # no valid state from now on
    silent_at = plant.last_valid_time
    times = []
    while loop.armed:
        times.append(plant.clock.now())  # the supervisor's clock in the coming tick
        loop.step()
    # The faulting tick is the first whose time is past the last valid state + 10 ms (1 tick = 1 ms).
    assert times[-1] - silent_at > WATCHDOG and times[-2] - silent_at <= WATCHDOG
    assert len(times) in (10, 11)
    t = loop.latest()
    assert np.all(t.tau == 0.0) and int(t.latched) == Fault.WATCHDOG and t.flag(FLAG_FAULT)
    np.testing.assert_array_equal(plant.sent[-1], [0.0, 0.0])
    assert not plant.enables[-1], "the device is told to disable in the same tick"
    age = loop.status().fault_log[-1]
    assert age["cause"] == "WATCHDOG" and age["value"] > WATCHDOG and age["limit"] == pytest.approx(WATCHDOG)
    assert plant.clock.now() - silent_at <= WATCHDOG + 2 * loop.period
    # Latched: the link coming back does not restart anything; reset alone does not arm.
    plant.silent = False
    loop.run_for(0.1)
    assert np.all(column(loop.history(0.1), "tau") == 0.0) and "WATCHDOG" in loop.fault
    refused = loop.submit(C.Arm())
    loop.step()
    assert not refused.result(0).accepted and "reset it first" in refused.result(0).reason
    loop.submit(C.ResetFault(sender="operator"))
    loop.run_for(0.05)
    assert plant.rebaselined == 1 and not loop.armed and np.all(plant.sent[-1] == 0.0)
    loop.submit(C.Arm(sender="operator"))
    loop.run_for(0.6)
    assert loop.armed and np.any(plant.sent[-1] != 0.0)


def test_nan_from_a_sensor_gives_zero_torque_in_that_tick_and_the_loop_runs_on():
    loop, plant = armed_hardware()
    plant.q = np.array([math.nan, 0.4])
    loop.step()
    t = loop.latest()
    np.testing.assert_array_equal(plant.sent[-1], [0.0, 0.0])
    assert int(t.latched) & Fault.NONFINITE_STATE and "NONFINITE_STATE" in loop.fault
    plant.q = np.radians([170.0, 25.0])
    loop.run_for(0.2)
    assert not loop.dead and np.all(column(loop.history(0.2), "tau") == 0.0)
    loop.submit(C.ResetFault())
    loop.submit(C.Arm())
    loop.run_for(0.6)
    assert loop.armed and np.all(np.isfinite(column(loop.history(0.6), "qd"))), "q̇ restarts cleanly after the gap"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("joint", [0, 1])
def test_a_measured_torque_that_is_not_finite_is_a_sensor_fault_with_zero_torque_at_once(bad, joint):
    """A state frame whose measured torque is NaN or ±inf (the device cannot read its torque sensor) latches
    NONFINITE_STATE in that very tick: zero torque to the device from it on, an event naming the measured torque,
    and the loop ticks on. Before, the supervisor never saw the measured torque and torque kept flowing."""
    loop, plant = armed_hardware()
    loop.run_for(0.05)
    assert loop.armed and np.any(plant.sent[-1] != 0.0), "torque flows before the bad frame"
    plant.tau_measured = np.where(np.arange(2) == joint, bad, 3.0)
    loop.step()
    np.testing.assert_array_equal(plant.sent[-1], [0.0, 0.0])
    assert int(loop.latest().latched) & Fault.NONFINITE_STATE and "NONFINITE_STATE" in loop.fault
    events = [e for e in loop.supervisor.log.recent() if e["cause"] == "NONFINITE_STATE"]
    assert [(e["joint"], e["quantity"]) for e in events] == [(("hip", "knee")[joint], "q, qd or tau_measured")]
    assert events[0]["value"] is None and str(bad) in events[0]["text"], "the non-finite reading, in words"
    plant.tau_measured = np.zeros(2)
    loop.run_for(0.2)
    assert not loop.dead and np.all(np.array(plant.sent[-200:]) == 0.0), "latched: zero until reset and Arm"


@pytest.mark.parametrize(
    ("q", "fault"),
    [((1e308, 0.4), Fault.NONFINITE_STATE), ((math.pi, -1e300), Fault.ROM_PAST),
     ((math.radians(300.0), 0.4), Fault.ROM_PAST)],
)  # fmt: skip
def test_a_state_outside_the_range_is_judged_before_the_law_computes_with_it(q, fault):
    """An absurd but finite angle (1e308, whose estimated q̇ is inf: a sensor fault) or one merely past the range:
    the law does not run on it (no command, no NaN from the law's trigonometry), the supervisor latches the fault
    with zero torque in that tick, and the loop ticks on. Before, the law computed with such a state (1e308 gave
    a non-finite command, latched as NONFINITE_COMMAND: the law's fault, not the sensor's)."""
    loop, plant = armed_hardware()
    last = loop.controller.last
    plant.q = np.array(q)
    loop.step()
    t = loop.latest()
    np.testing.assert_array_equal(plant.sent[-1], [0.0, 0.0])
    assert int(t.latched) & fault and not int(t.latched) & Fault.NONFINITE_COMMAND, loop.fault
    np.testing.assert_array_equal(t.tau_cmd, [0.0, 0.0])
    assert math.isnan(t.d) and loop.controller.last is last, "the law did not run on that state"
    loop.run_for(0.1)
    assert not loop.dead and np.all(column(loop.history(0.1), "tau") == 0.0)


def test_an_absurd_finite_measured_torque_is_a_latched_fault_naming_it_and_a_plausible_one_is_none():
    """Absurd as well as non-finite (issue 17): a finite reading above twice the torque limit (1e6 N·m) latches
    IMPLAUSIBLE_STATE in that very tick, naming the measured torque, and the loop ticks on at zero torque; a large
    reading within twice the limit (a drive at its limit, a sensor near its range's end) is no fault. Before, the
    check was on finiteness only and 1e6 N·m went unremarked."""
    loop, plant = armed_hardware()
    plant.tau_measured = np.array([190.0, -190.0])  # within twice the 100 N·m limit
    loop.run_for(0.05)
    assert loop.armed and loop.fault is None
    plant.tau_measured = np.array([1e6, -1e6])
    loop.step()
    np.testing.assert_array_equal(plant.sent[-1], [0.0, 0.0])
    assert int(loop.latest().latched) & Fault.IMPLAUSIBLE_STATE and "IMPLAUSIBLE_STATE" in loop.fault
    events = [e for e in loop.supervisor.log.recent() if e["cause"] == "IMPLAUSIBLE_STATE"]
    assert [(e["joint"], e["quantity"], e["value"]) for e in events] == [
        ("hip", "tau_measured [N·m]", 1e6),
        ("knee", "tau_measured [N·m]", -1e6),
    ]
    loop.run_for(0.2)
    assert not loop.dead and np.all(np.array(plant.sent[-200:]) == 0.0)


@pytest.mark.parametrize(("bit", "fault"), [("device_stop", Fault.DEVICE_STOP), ("device_fault", Fault.DEVICE_FAULT)])
def test_the_devices_stop_and_fault_bits_latch_while_armed_and_block_arming(bit, fault):
    loop, plant = armed_hardware()
    setattr(plant, bit, True)
    loop.step()
    assert int(loop.latest().latched) == fault and np.all(plant.sent[-1] == 0.0)
    loop.submit(C.ResetFault())
    loop.step()
    block = loop.arm_block()
    assert "device" in block and loop.status().safety.arm_block == block
    refused = loop.submit(C.Arm())
    loop.step()
    assert not refused.result(0).accepted and refused.result(0).reason == block
    assert int(loop.latest().latched) == 0, "disarmed, the bit blocks arming instead of latching again"
    setattr(plant, bit, False)
    ok = loop.submit(C.Arm())
    loop.step()
    assert ok.result(0).accepted


def test_arming_is_refused_when_the_safety_limits_exceed_the_devices():
    plant = HardwareStandIn()
    plant.device_limits = (np.radians([120.0, 0.0]), np.radians([250.0, 100.0]), np.array([60.0, 60.0]))
    loop = ControlLoop(plant, AdaptiveFFC(GaitPath.normative()), clock=plant.clock)
    refused = loop.submit(C.Arm())
    loop.step()
    assert not refused.result(0).accepted and "device" in refused.result(0).reason
    too_wide = loop.submit(C.SetSafetyLimits(SafetyLimits(torque_limit=(80.0, 80.0))))
    narrow = SafetyLimits(
        torque_limit=(60.0, 60.0), q_min=(math.radians(120.0), 0.0), q_max=(math.radians(250.0), math.radians(100.0))
    )
    fits = loop.submit(C.SetSafetyLimits(narrow))
    arm = loop.submit(C.Arm())
    loop.step()
    assert not too_wide.result(0).accepted and "device" in too_wide.result(0).reason
    assert fits.result(0).accepted and arm.result(0).accepted and loop.supervisor.limits == narrow


def test_lowering_limits_applies_at_once_while_raising_them_needs_disarmed():
    loop = build_loop(LoopConfig(history_seconds=2.0), clock=FakeClock())
    loop.run_for(1.0)
    low = loop.supervisor.limits.replace(torque_limit=(20.0, 20.0))
    lowered = loop.submit(C.SetSafetyLimits(low))
    loop.run_for(0.5)
    assert lowered.result(0).accepted
    assert np.all(np.abs(column(loop.history(0.5), "tau")) <= 20.0) and loop.armed
    high = low.replace(torque_limit=(100.0, 100.0))
    raised = loop.submit(C.SetSafetyLimits(high))
    loop.step()
    assert not raised.result(0).accepted and "disarmed" in raised.result(0).reason
    loop.submit(C.Disarm())
    raised = loop.submit(C.SetSafetyLimits(high))
    loop.step()
    assert raised.result(0).accepted and loop.supervisor.limits == high and not loop.armed


def test_adaptation_holds_on_every_tick_a_limit_engages_and_while_disarmed():
    loop = build_loop(LoopConfig(history_seconds=6.0), clock=FakeClock())
    loop.run_for(5.0)
    loop.submit(C.Disarm())
    loop.run_for(0.5)
    h = loop.history(5.5)
    a_hat, faults = column(h, "a_hat"), column(h, "faults").astype(int)
    moved = np.any(a_hat[1:] != a_hat[:-1], axis=1)
    limited = (faults[1:] & (Fault.TORQUE_LIMIT | Fault.RATE_LIMIT | Fault.ROM_NEAR)) != 0
    disarmed = (column(h, "flags")[1:].astype(int) & FLAG_DISARMED) != 0
    assert np.count_nonzero(limited) > 10 and np.count_nonzero(disarmed) == 500, "both cases occur"
    assert not np.any(moved & limited) and not np.any(moved & disarmed)
    assert np.count_nonzero(moved) > 1000, "and it adapts otherwise"


@pytest.mark.slow
def test_a_fuzzed_controller_output_never_gets_past_the_limits(monkeypatch):
    """Random torques (huge, tiny, NaN, ±inf) from the control law, on a leg near its joint limits: the law is
    given random parameters (τ = W â + Jᵀ R F: a huge â gives a huge τ, a NaN or infinite one a non-finite τ)."""
    rng = np.random.default_rng(6)

    def fuzzed_parameters(self):
        kind = rng.integers(5)
        a = [rng.normal(0, 3, 8), rng.normal(0, 300, 8), rng.uniform(-1e8, 1e8, 8),
             np.r_[math.nan, np.ones(7)], np.r_[rng.choice([np.inf, -np.inf]), np.zeros(7)]][kind]  # fmt: skip
        if kind >= 3 and rng.random() < 0.997:  # non-finite about once a second: long armed stretches between
            a = rng.normal(0, 5, 8)
        return a

    monkeypatch.setattr(AdaptiveFFC, "law_parameters", fuzzed_parameters)
    lim = SafetyLimits()
    plant = HardwareStandIn()
    loop = ControlLoop(plant, AdaptiveFFC(GaitPath.normative()), clock=plant.clock, safety_limits=lim)
    lo, hi = np.array(lim.q_min), np.array(lim.q_max)
    ticks, latched = 20_000, 0
    q, target = np.radians([170.0, 25.0]), np.radians([170.0, 25.0])
    for k in range(ticks):
        if not loop.armed:
            latched += loop.fault is not None
            loop.submit(C.ResetFault())
            loop.submit(C.Arm())
            q = np.clip(q, lo + 0.01, hi - 0.01)  # the leg is back inside its range
        if k % 600 == 0:  # the leg moves (≤ 3 rad/s) towards a new pose, now and then past a limit
            target = rng.uniform(lo - 0.05, hi + 0.05) if rng.random() < 0.3 else rng.uniform(lo + 0.3, hi - 0.3)
        q = q + np.clip(target - q, -3.0 * loop.period, 3.0 * loop.period)
        plant.q = q
        loop.step()
    sent = np.array(plant.sent)
    assert np.all(np.isfinite(sent)) and np.all(np.abs(sent) <= np.array(lim.torque_limit))
    step = np.abs(np.diff(sent, axis=0))
    to_zero = sent[1:] == 0.0  # stopping for a fault, or a joint's outward torque at its limit band, is immediate
    assert np.all(
        step[~to_zero] <= np.broadcast_to(np.array(lim.torque_rate_limit) * loop.period + 1e-9, step.shape)[~to_zero]
    )
    h = loop.history()
    q, tau = column(h, "q"), column(h, "tau")
    outward = ((q < np.array(lim.q_min) + lim.rom_margin) & (tau < 0)) | (
        (q > np.array(lim.q_max) - lim.rom_margin) & (tau > 0)
    )
    assert not np.any(outward), "no torque pushes further out near a joint limit"
    counts = loop.supervisor.log.counts
    assert latched > 50 and counts["NONFINITE_COMMAND"] > 10 and counts["ROM_PAST"] > 10
    assert counts["TORQUE_LIMIT"] > 100 and counts["RATE_LIMIT"] > 100 and counts["ROM_NEAR"] > 10
    assert np.count_nonzero(np.any(sent != 0.0, axis=1)) > ticks // 4, "the fuzz reached the actuators often"


def watchdog_faults(loop: ControlLoop, plant: HardwareStandIn, n: int) -> None:
    """``n`` watchdog faults: the stand-in goes silent for 20 ms, then the operator resets and re-arms."""
    for _ in range(n):
        plant.silent = True
        loop.run_for(0.02)
        plant.silent = False
        loop.submit(C.ResetFault())
        loop.submit(C.Arm())
        loop.run_for(0.6)


def test_the_fault_log_never_blocks_the_loop_when_its_handler_does():
    release = threading.Event()
    seen: list[str] = []

    class Stuck(logging.Handler):
        def emit(self, record):
            release.wait(10.0)
            seen.append(record.getMessage())

    logger = logging.getLogger("exoffc.test.stuck")
    logger.addHandler(Stuck())
    logger.propagate = False
    loop, plant = armed_hardware()
    loop.supervisor.log = FaultLog(logger)
    done = threading.Event()

    def run():
        watchdog_faults(loop, plant, 5)
        done.set()

    worker = threading.Thread(target=run)
    worker.start()
    worker.join(30.0)
    assert done.is_set(), "the loop finished while the log handler was stuck"
    assert loop.supervisor.log.counts["WATCHDOG"] == 5 and seen == []
    release.set()
    for _ in range(200):
        if len([m for m in seen if "WATCHDOG" in m]) == 5:
            break
        threading.Event().wait(0.01)
    assert len([m for m in seen if "WATCHDOG" in m]) == 5, "and every fault reached the log afterwards"


def test_a_logger_that_raises_is_counted_and_the_log_goes_on():
    class Broken(logging.Handler):
        def emit(self, record):
            raise OSError("disk full (injected)")

    logger = logging.getLogger("exoffc.test.broken")
    logger.addHandler(Broken())
    logger.propagate = False
    log = FaultLog(logger)
    loop, plant = armed_hardware()
    loop.supervisor.log = log
    watchdog_faults(loop, plant, 3)
    for _ in range(200):
        if log.write_errors >= 3:
            break
        threading.Event().wait(0.01)
    assert log.write_errors == 3, "each failed write is counted, none silently dropped"
    assert log.counts["WATCHDOG"] == 3 and [e["cause"] for e in log.recent()] == ["WATCHDOG"] * 3
    assert loop.armed and loop.status().safety.log_write_errors == 3, "the loop ran on and says so"


def test_the_compiled_supervisor_is_ready_before_the_first_tick():
    """A loop's supervisor compiles (or loads) its core when built, for the types every tick passes: ticks,
    a fault and its events compile nothing. In a fresh process, so that nothing else compiled it first."""
    import subprocess
    import sys

    script = """
import numpy as np
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.safety.supervise_kernel import supervise_legs
print(len(supervise_legs.signatures))
loop = build_loop(LoopConfig(history_seconds=1.0), clock=FakeClock())
print(len(supervise_legs.signatures))
loop.run_for(0.2)
loop.supervisor.check(np.array([np.nan, 0.3]), np.zeros(2), np.zeros(2), 0.3, 0.3)
print(len(supervise_legs.signatures), loop.supervisor.cause is not None)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split("\n")[:3] == ["0", "1", "1 True"], out.stdout + out.stderr
