"""The control loop driving the emulated exoskeleton over real UDP on 127.0.0.1, the emulator in its own process.

What a user meets with ``exoffc emulate`` in one terminal and the loop in another: the closed loop
converges through the link (lockstep, so two busy cores cannot starve it), every injected fault is
detected, counted, shown and survived (free-running), killing the emulator zeroes the torque and
latches the watchdog, and STOP holds on the device until an operator resets it. Timings are
measured in benchmarks/bench_link.py, not asserted here.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time

import numpy as np
import pytest

from exoffc_core.errors import ExoffcError
from exoffc_core.realtime import DEVICE_PRIORITY, LOOP_PRIORITY
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.metrics import cycles_from_history
from exoffc_core.runtime.process import LoopConfig, ProcessClient, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.safety.supervise import Fault, SafetyLimits

pytestmark = pytest.mark.realtime

LISTENING = re.compile(r"exoffc emulator listening on udp://127\.0\.0\.1:(\d+)")


# The emulator at real-time priority, below the loop's: a device has a processor of its own, and this one
# shares two cores with the tests.


class EmulatorProcess:
    """``exoffc emulate`` in a subprocess; fault commands go to its stdin."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "exoffc_app.main", "emulate", "--port", "0",
             "--realtime-priority", str(DEVICE_PRIORITY), *args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1,
        )  # fmt: skip
        line = self.proc.stdout.readline()
        match = LISTENING.search(line)
        assert match, f"no listening line: {line!r} {self.proc.stderr.read() if self.proc.poll() is not None else ''}"
        self.address = f"127.0.0.1:{match.group(1)}"

    def say(self, line: str) -> str:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        answer = self.proc.stdout.readline().strip()
        assert answer.startswith("ok"), answer
        return answer

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(5)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.kill()
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            f.close()


@pytest.fixture
def lockstep():
    # Lockstep: the device moves only with commands, so a host paused by a busy machine holds it
    # still; T_dev is raised so such a pause is not taken for a dead host (tested elsewhere at 20 ms).
    # The simulated loop's default patient: a passive Table 1 leg.
    emu = EmulatorProcess("--lockstep", "--command-timeout", "1.0", "--effort", "0", "--passive-damping", "0")
    yield emu
    emu.close()


# Free-running, the device streams on its own clock and the host's watchdog runs on the wall clock. Two busy
# cores (or two CPU-bound processes beside the tests) pause this test process's loop thread by more than the
# 10 ms default often enough (seen: 6 trips in one 25 s run), and the device's 20 ms command timeout
# likewise: both floors are raised here, as an integrator raises them for a link with more latency
# (``SafetyLimits.watchdog_min_s``, ``exoffc emulate --command-timeout``). That the watchdogs fire at their
# limits is tested on the supervisor's own clock (tests/safety/test_supervise.py) and on the device's
# (tests/hardware/test_device_watchdog.py); the latency from a dead device to zero torque is measured in
# benchmarks/bench_link.py.
WATCHDOG_S = 0.1
DEVICE_COMMAND_TIMEOUT_S = 0.5


@pytest.fixture
def free_running():
    emu = EmulatorProcess("--command-timeout", str(DEVICE_COMMAND_TIMEOUT_S))
    yield emu
    emu.close()


def rms_d_per_cycle(loop) -> np.ndarray:
    return np.array(
        [c.rms_abs_d for c in cycles_from_history(loop.history(), loop.controller.path.length, loop.period)]
    )


def test_the_closed_loop_through_the_link_converges_as_in_simulation(lockstep):
    hw = build_loop(LoopConfig(hardware=lockstep.address, history_seconds=25.0))
    sim = build_loop(LoopConfig(history_seconds=25.0), clock=FakeClock())
    try:
        assert hw.status().source == "hardware" and hw.status().link["mode"] == "lockstep"
        arm = hw.submit(C.Arm())
        hw.run_for(20.0)  # 20 000 exchanges; the device advances one period per command
        assert arm.result(0).accepted and hw.fault is None, hw.fault
        sim.run_for(20.0)
        d_hw, d_sim = rms_d_per_cycle(hw), rms_d_per_cycle(sim)
        print("RMS |d| per cycle [mm], link:", np.round(d_hw * 1e3, 2), "simulation:", np.round(d_sim * 1e3, 2))
        assert len(d_hw) >= 6 and len(d_sim) >= 6
        # Learning from zero, both settle to the same millimetre-level tracking error.
        assert d_hw[-1] < 0.6 * d_hw[0] and np.all(np.diff(d_hw[1:]) < 0.2e-3), "it converges"
        assert np.mean(d_hw[-3:]) < 0.004
        # The link's loop uses the device's q̇, the simulation's its filtered difference: close, not equal.
        assert np.mean(d_hw[-3:]) == pytest.approx(np.mean(d_sim[-3:]), rel=0.3)
        a_hw, a_sim = hw.controller.a_hat, sim.controller.a_hat
        cos = a_hw @ a_sim / (np.linalg.norm(a_hw) * np.linalg.norm(a_sim))
        assert np.linalg.norm(a_hw) > 10.0 and cos > 0.9, "it learned a compensation, of the same shape"
        status = hw.status().link
        assert status["counters"].get("accepted", 0) >= 19_000
        assert status["counters"].get("crc", 0) == 0 and status["counters"].get("session", 0) == 0
    finally:
        hw.close()
        sim.close()


STALL_RETRIES = 5
"""A host stall longer than the watchdog trips it, and the torque the device holds meanwhile can carry the knee
past its range: the supervisor latching these is the correct response, so an arm is retried, and nothing else
may undo it."""
STALL_FAULTS = ("WATCHDOG", "ROM_PAST", "VELOCITY")


def stall_fault(loop) -> bool:
    """True when what the loop latched is what a host stall causes (printed, for ``scripts/under_load``)."""
    fault = str(loop.fault)
    print("[stall]", next((name for name in STALL_FAULTS if name in fault), fault))
    return any(name in fault for name in STALL_FAULTS)


def arm_until_running(loop, sender: str = "operator") -> None:
    """Arm (resetting a latched fault first) until the loop is armed with torque flowing after the arming
    ramp; only what a host stall causes (``STALL_FAULTS``) may undo an attempt. After a protective stop the
    emulated patient's own effort moves the leg back inside the range, where Arm is taken again."""
    for attempt in range(STALL_RETRIES):
        if attempt:
            assert stall_fault(loop), loop.fault
        if loop.fault is not None:
            assert loop.submit(C.ResetFault(sender=sender)).result(2.0).accepted
        if not wait_for(lambda: loop.arm_block() == "", 5.0):
            assert loop.fault is not None, f"Arm stays refused: {loop.arm_block()}"
            continue  # a stall latched again meanwhile
        result = loop.submit(C.Arm(sender=sender)).result(2.0)
        if result.accepted:
            time.sleep(0.7)  # through the arming ramp
            if loop.armed and np.any(loop.latest().tau != 0.0):
                return
        else:
            assert loop.fault is not None, result.reason
    raise AssertionError(f"not armed after {STALL_RETRIES} attempts: {loop.fault}")


def armed_running(address: str):
    limits = SafetyLimits(watchdog_min_s=WATCHDOG_S)
    loop = build_loop(LoopConfig(hardware=address, history_seconds=5.0, safety=limits, realtime_priority=LOOP_PRIORITY))
    loop.start()
    arm_until_running(loop)
    return loop


def rows_since(loop, tick: int) -> np.ndarray:
    """Telemetry rows of the ticks after ``tick`` (by tick, not by time: on hardware ``t`` is the device's
    clock, which stops with the device, and a busy machine skips ticks)."""
    rows = loop.history()
    return rows[column(rows, "tick") > tick]


def wait_for(condition, timeout: float = 3.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.01)
    return condition()


def frames(n: dict) -> int:
    return n.get("accepted", 0)


# (fault command, what the link or the supervisor must show given (link status, counter increments), does the
# supervisor latch?). Counts are in proportion to the frames the host took in: a busy machine reads fewer.
FAULTS = [
    # Frames lost: about 0.4 per frame taken in is expected at 30 %.
    ("drop_pct=30", lambda s, n: frames(n) > 100 and n.get("seq_gap", 0) > 0.2 * frames(n), None),
    ("duplicate_pct=30", lambda s, n: frames(n) > 100 and n.get("duplicate", 0) > 0.1 * frames(n), None),
    ("reorder_pct=30", lambda s, n: frames(n) > 100 and n.get("out_of_order", 0) > 0.02 * frames(n), None),
    ("corrupt_pct=30", lambda s, n: frames(n) > 100 and n.get("crc", 0) + n.get("magic", 0) > 0.1 * frames(n), None),
    ("delay_s=0.004", lambda s, n: (s["quality"]["latency_p99_ms"] or 0) > 4.0, None),
    ("freeze=true", lambda s, n: n.get("duplicate", 0) > 5, "WATCHDOG"),
    ("silent=true", lambda s, n: s["stale"], "WATCHDOG"),
    ("nan=true", lambda s, n: "ENCODER" in s["fault_bits"], "NONFINITE_STATE"),
    # NaN measured torque with no fault bit: frames keep coming and are taken (no link error), the host latches.
    ("nan_torque=true", lambda s, n: frames(n) > 100 and "ENCODER" not in s["fault_bits"], "NONFINITE_STATE"),
]


def link_counters(loop) -> dict:
    """The link's counters now (``status().link`` refreshes every 200 ticks; a copy may meet a new key)."""
    for _ in range(10):
        try:
            return dict(loop.plant.counters)
        except RuntimeError:  # dictionary changed size during iteration
            continue
    return dict(loop.plant.counters)


def rows_from_latch(loop, tick: int, fault: str) -> np.ndarray:
    """Telemetry rows from the first tick after ``tick`` with ``fault`` latched, on."""
    rows = rows_since(loop, tick)
    bit = Fault[fault].value
    latched = (column(rows, "latched").astype(np.int64) & bit) != 0
    assert latched.any(), (fault, "never latched")
    return rows[int(np.argmax(latched)) :]


def inject(emulator, loop, command: str):
    """Inject ``command`` for 0.6 s; (status, counter increments, the tick before it started)."""
    before, t0 = link_counters(loop), int(loop.latest().tick)
    emulator.say(command)
    time.sleep(0.6)
    after, st = link_counters(loop), loop.status()
    return st, {k: v - before.get(k, 0) for k, v in after.items()}, t0


def test_killing_the_emulator_zeroes_the_torque_and_shows_the_watchdog_fault(free_running):
    loop = armed_running(free_running.address)
    try:
        t0 = int(loop.latest().tick)
        free_running.kill()
        assert wait_for(lambda: not loop.armed), "the loop saw the device go"
        time.sleep(0.1)
        st = loop.status()
        assert "WATCHDOG" in st.safety.latched and "WATCHDOG" in st.fault and st.link["stale"]
        assert st.fault_log[-1]["cause"] == "WATCHDOG"
        assert np.all(column(rows_from_latch(loop, t0, "WATCHDOG"), "tau") == 0.0)
        assert loop.running and not loop.dead
        assert not loop.plant.enable
    finally:
        loop.close()


def test_each_injected_fault_is_detected_counted_shown_and_survived(free_running):
    loop = armed_running(free_running.address)
    try:
        for command, seen, latches in FAULTS:
            for _ in range(STALL_RETRIES):
                st, diff, t0 = inject(free_running, loop, command)
                print(command, diff)
                assert seen(st.link, diff), (command, diff, st.link["quality"])
                if latches is not None or loop.armed:
                    break
                # A degraded link that survives alone may still trip with a host stall.
                assert stall_fault(loop), (command, loop.fault)
                free_running.say("clear")
                arm_until_running(loop)
            if latches is None:
                assert loop.armed, (command, loop.fault)
            else:
                assert latches in st.safety.latched, (command, st.safety)
                assert np.all(column(rows_from_latch(loop, t0, latches), "tau") == 0.0), command
            assert loop.running and not loop.dead
            free_running.say("clear")
            time.sleep(0.1)
            if not loop.armed:
                arm_until_running(loop)
            assert loop.armed and np.any(loop.latest().tau != 0.0), (command, loop.fault)
    finally:
        loop.close()


def test_stop_from_a_second_client_holds_on_the_device_until_reset(free_running):
    loop = armed_running(free_running.address)
    try:
        t0 = int(loop.latest().tick)
        assert loop.submit(C.Stop(sender="viewer-2")).result(2.0).accepted
        time.sleep(0.1)
        st = loop.status()
        assert st.stop_latched and int(loop.latest().latched) & Fault.STOP
        # (status() refreshes the link's part every 200 ticks: wait for the device's next report.)
        assert wait_for(lambda: "STOP_LATCHED" in loop.status().link["status_bits"]), "the device latched the stop too"
        assert not loop.submit(C.Arm(sender="clinician")).result(2.0).accepted
        time.sleep(0.3)
        assert np.all(column(rows_from_latch(loop, t0, "STOP"), "tau") == 0.0), "nothing restarts by itself"
        assert loop.submit(C.ResetFault(sender="operator")).result(2.0).accepted
        assert wait_for(lambda: "STOP_LATCHED" not in loop.status().link["status_bits"])
        assert np.all(loop.latest().tau == 0.0), "reset does not re-arm"
        arm_until_running(loop)
        assert "ENABLED" in loop.status().link["status_bits"]
    finally:
        loop.close()


def test_no_device_at_the_address_is_a_clear_error_and_no_loop_process_is_left():
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a port where nobody answers
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        with pytest.raises(ExoffcError, match=f"127.0.0.1:{port}") as err:
            ProcessClient(LoopConfig(hardware=f"127.0.0.1:{port}"))
    assert "loop could not be built" in str(err.value)
