"""Clocks for the control loop: the monotonic wall clock, and a fake clock for deterministic, fast runs."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Monotonic time [s]."""

    def sleep_until(self, t: float) -> None:
        """Return at (or soon after) time t [s]."""


class MonotonicClock:
    """Wall clock: ``time.monotonic``; sleeps until the deadline, spinning its last ``spin`` seconds if asked.

    Args:
        spin: Seconds before each deadline spent busy-waiting instead of asleep (default none). Measured at
            1 kHz on 2 cores (docs/loop.md): a 0.2 ms spin costs 14–19 % of a core and brings the p99 period
            error from about 0.05 ms to 0.002 ms; the p99.9 stays 0.1–0.2 ms under SCHED_FIFO either way.
    """

    def __init__(self, spin: float = 0.0) -> None:
        if not (0.0 <= spin < 0.01):
            raise ValueError(f"spin must be in [0, 10 ms), got {spin!r} s")
        self.spin = spin

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        rest = t - time.monotonic() - self.spin
        if rest > 0:
            time.sleep(rest)
        while time.monotonic() < t:
            pass


class FakeClock:
    """A clock that jumps to each deadline at once: deterministic, as fast as the machine allows."""

    def __init__(self, start: float = 0.0) -> None:
        self.t = start

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


__all__ = ["Clock", "FakeClock", "MonotonicClock"]
