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
    """Wall clock: ``time.monotonic``; sleeps to just before the deadline, then spins the last 0.2 ms."""

    SPIN = 0.0002

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        rest = t - time.monotonic() - self.SPIN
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
