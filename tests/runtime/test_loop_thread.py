"""The loop's background thread (``runtime.loop_thread``) on fake clocks: deadlines, speed, overruns, endings."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.loop import ControlLoop
from exoffc_core.runtime.loop_thread import LoopThread
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.runtime.timing import LoopTiming


class StallingClock(FakeClock):
    """A fake clock on which one tick, the ``stall_at``-th sleep, takes ``stall`` seconds (a host stall).

    With ``hold_at``, the loop's thread is held (for real) at its first sleep past that time until ``release``:
    a fake clock runs as fast as the machine, so without it the test's own polling decides how far the loop
    runs, and the window the test reads may no longer hold the stall (a fast tick or a busy machine)."""

    def __init__(self, stall_at: int, stall: float, hold_at: float | None = None) -> None:
        super().__init__()
        self.sleeps, self.stall_at, self.stall, self.hold_at = 0, stall_at, stall, hold_at
        self._released = threading.Event()

    def release(self) -> None:
        self._released.set()

    def sleep_until(self, t: float) -> None:
        self.sleeps += 1
        if self.sleeps == self.stall_at:
            self.t += self.stall
        if self.hold_at is not None and self.t >= self.hold_at:
            self._released.wait(60.0)
        super().sleep_until(t)


def run_thread_until(loop: ControlLoop, clock: FakeClock, t: float) -> None:
    """The loop's own thread (its deadline scheduling) on a fake clock, until the clock reads ``t`` [s]."""
    with loop:
        deadline = time.monotonic() + 60.0
        while clock.now() < t and time.monotonic() < deadline:
            time.sleep(0.01)
        if isinstance(clock, StallingClock):
            clock.release()
    assert clock.now() >= t, "the loop thread did not advance the clock"


def test_the_thread_ticks_every_period_over_the_speed_factor_and_reports_the_speed():
    """Speed 2: ticks 0.5 ms of clock apart, plant time at twice the clock, and the row's speed says 2."""
    clock = FakeClock()
    loop = build_loop(LoopConfig(speed_factor=2.0, history_seconds=5.0), clock=clock)
    run_thread_until(loop, clock, 2.3)
    h = loop.history(1.0)
    np.testing.assert_allclose(column(h, "period"), 0.0005, rtol=1e-9)
    np.testing.assert_allclose(column(h, "speed_factor"), 2.0, rtol=1e-6)
    assert np.all(column(h, "overruns") == 0)
    t = column(h, "t")
    np.testing.assert_allclose(np.diff(t), 0.001, rtol=1e-9)  # the plant still advances one period per tick


def test_a_stall_longer_than_a_period_counts_one_overrun_and_no_catch_up_burst():
    """A 50 ms host stall: one overrun; the schedule restarts from the stall's end with one tick at once,
    not the 49 missed ones in a burst, then a tick per period again."""
    clock = StallingClock(stall_at=500, stall=0.05, hold_at=1.5)
    loop = build_loop(LoopConfig(history_seconds=5.0), clock=clock)
    run_thread_until(loop, clock, 1.5)
    h = loop.history(1.4)
    assert column(h, "t")[-1] < 1.6, "the loop was held at 1.5 s: the window holds the stall at 0.5 s"
    assert column(h, "overruns")[-1] == 1
    period = column(h, "period")
    late = int(np.flatnonzero(period > 0.002)[0])
    assert period[late] == pytest.approx(0.05, abs=1e-9)
    assert period[late + 1] == 0.0, "the deadline restarts at the late tick's end: the next tick at once"
    np.testing.assert_allclose(np.delete(period, [late, late + 1]), 0.001, rtol=1e-9)


def test_an_exception_in_a_tick_ends_the_thread_through_its_hooks_in_order():
    calls: list[str] = []
    ended = threading.Event()

    def step() -> None:
        if len(calls) == 3:
            raise OSError("sensor bus error (injected)")
        calls.append("step")

    def on_exit() -> None:
        calls.append("exit")
        ended.set()

    thread = LoopThread(step, lambda: 0.001, FakeClock(), LoopTiming(),
                        lambda exc: calls.append(f"exception {exc}"), on_exit)  # fmt: skip
    thread.start()
    assert ended.wait(10.0)
    assert calls == ["step"] * 3 + ["exception sensor bus error (injected)", "exit"]
    assert thread.stop(timeout=1.0) and not thread.alive
