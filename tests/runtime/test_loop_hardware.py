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
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.metrics import cycles_from_history
from exoffc_core.runtime.process import LoopConfig, ProcessClient, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.safety.supervise import Fault

pytestmark = pytest.mark.realtime

LISTENING = re.compile(r"exoffc emulator listening on udp://127\.0\.0\.1:(\d+)")


class EmulatorProcess:
    """``exoffc emulate`` in a subprocess; fault commands go to its stdin."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.main", "emulate", "--port", "0", *args],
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


@pytest.fixture
def free_running():
    emu = EmulatorProcess()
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


def armed_running(address: str):
    loop = build_loop(LoopConfig(hardware=address, history_seconds=5.0))
    loop.start()
    assert loop.submit(C.Arm()).result(2.0).accepted
    time.sleep(0.7)  # through the arming ramp
    assert loop.armed and np.any(loop.latest().tau != 0.0), loop.fault
    return loop


def wait_for(condition, timeout: float = 3.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.01)
    return condition()


def test_killing_the_emulator_zeroes_the_torque_and_shows_the_watchdog_fault(free_running):
    loop = armed_running(free_running.address)
    try:
        free_running.kill()
        assert wait_for(lambda: not loop.armed), "the loop saw the device go"
        time.sleep(0.1)
        st = loop.status()
        assert "WATCHDOG" in st.safety.latched and "WATCHDOG" in st.fault and st.link["stale"]
        assert st.fault_log[-1]["cause"] == "WATCHDOG"
        assert np.all(column(loop.history(0.05), "tau") == 0.0) and loop.running and not loop.dead
        assert not loop.plant.enable
    finally:
        loop.close()


# (fault command, what the link or the supervisor must show, does the supervisor latch?)
FAULTS = [
    # 20 %, not 30 %: with 30 % independent drops, 9 frames lost in a row (a correct 10 ms watchdog trip) come
    # in about 1 run in 120 of 0.6 s at 1 kHz, and a 3 ms host stall inside the run needs only 6 (about 1 in 3
    # where one lands); at 20 % these are 1 in 4000 and 1 in 30. Seen in CI: WATCHDOG at 10.6 ms during 30 %.
    ("drop_pct=20", lambda s: s["counters"].get("seq_gap", 0) > 50, None),
    ("duplicate_pct=30", lambda s: s["counters"].get("duplicate", 0) > 50, None),
    ("reorder_pct=30", lambda s: s["counters"].get("out_of_order", 0) > 20, None),
    ("corrupt_pct=30", lambda s: s["counters"].get("crc", 0) + s["counters"].get("magic", 0) > 50, None),
    ("delay_s=0.004", lambda s: (s["quality"]["latency_p99_ms"] or 0) > 4.0, None),
    ("freeze=true", lambda s: s["counters"].get("duplicate", 0) > 5, "WATCHDOG"),
    ("silent=true", lambda s: s["stale"], "WATCHDOG"),
    ("nan=true", lambda s: "ENCODER" in s["fault_bits"], "NONFINITE_STATE"),
]


def test_each_injected_fault_is_detected_counted_shown_and_survived(free_running):
    loop = armed_running(free_running.address)
    try:
        for command, seen, latches in FAULTS:
            before = dict(loop.plant.counters)
            free_running.say(command)
            time.sleep(0.6)
            st = loop.status()
            link = st.link
            diff = {k: v - before.get(k, 0) for k, v in link["counters"].items()}
            assert seen({**link, "counters": diff}), (command, diff, link["quality"])
            if latches is None:
                assert loop.armed, (command, loop.fault)
            else:
                assert latches in st.safety.latched, (command, st.safety)
                assert np.all(column(loop.history(0.2), "tau") == 0.0)
            assert loop.running and not loop.dead
            free_running.say("clear")
            time.sleep(0.1)
            for attempt in range(3):
                if loop.armed:
                    break
                if attempt:
                    # Only a host stall longer than the 10 ms watchdog (seen up to 54 ms on this shared
                    # 2-core machine) may undo a re-arm: the supervisor latching it is the correct response.
                    assert loop.fault is not None and "WATCHDOG" in str(loop.fault), (command, loop.fault)
                assert loop.submit(C.ResetFault(sender="operator")).result(2.0).accepted
                time.sleep(0.05)
                assert wait_for(lambda: loop.arm_block() == "", 2.0), loop.arm_block()
                assert loop.submit(C.Arm(sender="operator")).result(2.0).accepted, command
                time.sleep(0.6)
            assert loop.armed and np.any(loop.latest().tau != 0.0), (command, loop.fault)
    finally:
        loop.close()


def test_stop_from_a_second_client_holds_on_the_device_until_reset(free_running):
    loop = armed_running(free_running.address)
    try:
        assert loop.submit(C.Stop(sender="viewer-2")).result(2.0).accepted
        time.sleep(0.1)
        st = loop.status()
        assert st.stop_latched and int(loop.latest().latched) & Fault.STOP
        # (status() refreshes the link's part every 200 ticks: wait for the device's next report.)
        assert wait_for(lambda: "STOP_LATCHED" in loop.status().link["status_bits"]), "the device latched the stop too"
        assert np.all(column(loop.history(0.05), "tau") == 0.0)
        assert not loop.submit(C.Arm(sender="clinician")).result(2.0).accepted
        time.sleep(0.3)
        assert np.all(column(loop.history(0.3), "tau") == 0.0), "nothing restarts by itself"
        assert loop.submit(C.ResetFault(sender="operator")).result(2.0).accepted
        assert wait_for(lambda: "STOP_LATCHED" not in loop.status().link["status_bits"])
        assert np.all(loop.latest().tau == 0.0), "reset does not re-arm"
        assert loop.submit(C.Arm(sender="operator")).result(2.0).accepted
        time.sleep(0.7)
        assert np.any(loop.latest().tau != 0.0) and "ENABLED" in loop.status().link["status_bits"]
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
