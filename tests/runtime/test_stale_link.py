"""Stale versus lost, through the loop over real UDP on 127.0.0.1 (issue 17, item 9).

A device declares in its CONFIG how late its states may come (``state_gap``). A state older than
the watchdog time (10 ms at 1 kHz) gets zero torque at once and nothing latches; only once no
state has come for the declared gap does WATCHDOG latch, with a text that says what was measured.
The emulator runs lockstep, so ticks are time: the silence lasts a number of ticks whatever the
machine's load (each tick waits one period for a reply that does not come).
"""

from __future__ import annotations

import numpy as np
import pytest

from exoffc_core.hardware import device_config as dc
from exoffc_core.hardware.emulator.device import Emulator
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.safety.supervise import Fault


def armed_loop(emu: Emulator):
    loop = build_loop(LoopConfig(hardware=f"127.0.0.1:{emu.port}", history_seconds=5.0))
    loop.plant.reply_timeout = 0.005  # a silent tick waits this long for the reply that does not come (not 0.1 s)
    loop.run_for(0.05)  # disarmed frames first: they clear the device's latch of the new session
    arm = loop.submit(C.Arm())
    loop.run_for(1.0)
    assert arm.result(0).accepted, arm.result(0).reason  # the arming ramp (0.5 s) is done
    assert loop.armed and loop.fault is None, loop.fault
    return loop


def silence(loop, emu: Emulator, seconds: float) -> np.ndarray:
    """The device says nothing for ``seconds`` of loop time; returns the telemetry of those ticks."""
    t0 = int(loop.latest().tick)
    emu.set_faults(silent=True)
    loop.run_for(seconds)
    emu.set_faults(silent=False)
    h = loop.history()
    return h[column(h, "tick") > t0]


def counts(loop) -> dict[str, int]:
    """Every fault event since the start by cause (a STALE is counted, not kept in the log of latched ones)."""
    return loop.status().safety.event_counts


@pytest.fixture
def emulator(request):
    with Emulator(port=0, lockstep=True, command_timeout=1.0, state_gap=request.param) as e:
        yield e


@pytest.mark.parametrize("emulator", [0.1], indirect=True)
def test_a_silence_shorter_than_the_declared_gap_zeroes_the_torque_and_latches_nothing(emulator):
    loop = armed_loop(emulator)
    try:
        assert loop.status().link["device"]["state_gap_ms"] == pytest.approx(100.0)
        assert loop.status().safety.lost_after_s == pytest.approx(0.1)
        rows = silence(loop, emulator, 0.04)
        tau, faults = column(rows, "tau"), column(rows, "faults").astype(np.int64)
        stale = (faults & int(Fault.STALE)) != 0
        # Zero torque from the first tick whose state is older than the 10 ms watchdog time, to the silence's end.
        first = int(np.argmax(stale))
        assert stale.any() and 9 <= first <= 12, first
        assert np.all(stale[first:]) and np.all(tau[first:] == 0.0)
        assert np.any(tau[:first] != 0.0), "torque flowed until the state was late"
        assert loop.fault is None and loop.armed and counts(loop).get("STALE") == 1 and "WATCHDOG" not in counts(loop)
        # A fresh state: torque returns (through the rate limit), still armed, nothing latched.
        loop.run_for(0.2)
        after = loop.history(0.1)
        assert loop.armed and loop.fault is None
        assert np.all((column(after, "faults").astype(np.int64) & int(Fault.STALE)) == 0)
        assert np.all(np.abs(column(after, "tau")).sum(axis=1) > 0.0)
    finally:
        loop.close()


@pytest.mark.parametrize("emulator", [0.1], indirect=True)
def test_a_silence_longer_than_the_declared_gap_latches_the_watchdog_and_says_what_was_measured(emulator):
    loop = armed_loop(emulator)
    try:
        rows = silence(loop, emulator, 0.15)
        faults = column(rows, "latched").astype(np.int64)
        lost = (faults & int(Fault.WATCHDOG)) != 0
        first = int(np.argmax(lost))
        assert lost.any() and 99 <= first <= 103, first  # 0.1 s of ticks without a state
        assert np.all(column(rows, "tau")[10:] == 0.0)
        assert not loop.armed and "WATCHDOG" in loop.fault
        assert "no state from the device for 10" in loop.fault and "declares gaps up to 100 ms" in loop.fault
        assert "its states:" in loop.fault and "gap" in loop.fault, loop.fault  # the stream's gaps, measured
        event = loop.status().fault_log[-1]
        assert event["cause"] == "WATCHDOG" and event["limit"] == pytest.approx(0.1)
    finally:
        loop.close()


@pytest.mark.parametrize("emulator", [0.0], indirect=True)
def test_a_device_that_declares_no_gap_is_lost_at_the_watchdog_time(emulator):
    loop = armed_loop(emulator)
    try:
        rows = silence(loop, emulator, 0.04)
        lost = (column(rows, "latched").astype(np.int64) & int(Fault.WATCHDOG)) != 0
        first = int(np.argmax(lost))
        assert lost.any() and 9 <= first <= 12, first
        assert "STALE" not in counts(loop)
    finally:
        loop.close()


def test_the_emulator_declares_its_gap_and_watchdog_in_its_config():
    with Emulator(port=0, lockstep=True, command_timeout=0.5, state_gap=0.25) as e:
        cfg = dc.decode_config(dc.encode_config(e.config))
        assert (cfg.state_gap, cfg.command_timeout) == (0.25, 0.5)
    with pytest.raises(ValueError, match="state_gap"):
        Emulator(port=0, state_gap=0.6)
