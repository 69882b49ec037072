"""How fresh the plant's state is, on the clock the safety supervisor judges it by."""

from __future__ import annotations

import math

from exoffc_core.plant import Plant
from exoffc_core.runtime.clock import Clock


class StateFreshness:
    """The supervisor's clock and the time of the last valid state on it.

    Where the plant advances one period per tick (the simulated leg, a lockstep device) the clock
    is loop time (ticks × T), so a stalled host does not read as a lost device, and a state is
    fresh at the tick its reply arrived. For a free-running device it is the monotonic clock, the
    one the link stamps its frames with. A plant with no device link is always fresh.
    """

    def __init__(self, plant: Plant, clock: Clock) -> None:
        self._plant, self._clock = plant, clock
        self._seen = plant.last_valid_time
        self._fresh_at = 0.0  # a link is connected once its first state came

    def safety_time(self, loop_time: float) -> float:
        """The supervisor's clock [s], given the loop time [s]."""
        return loop_time if self._plant.capabilities.ticks_are_time else self._clock.now()

    def last_valid(self, now: float) -> float:
        """When the last valid state came, on the supervisor's clock (NaN: none yet)."""
        plant = self._plant
        if not plant.capabilities.device:
            return now
        last = plant.last_valid_time
        if not plant.capabilities.ticks_are_time:
            return math.nan if last is None else last
        if last != self._seen:  # a lockstep reply arrived since the last tick: fresh now
            self._seen, self._fresh_at = last, now
        return self._fresh_at

    def stale(self, now: float, timeout: float) -> bool:
        """No valid state within ``timeout`` [s] of ``now`` on the supervisor's clock (none yet: stale)."""
        return not (now - self.last_valid(now) <= timeout)
