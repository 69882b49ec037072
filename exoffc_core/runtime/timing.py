"""The running loop's wall-clock figures: period, overruns, compute time, achieved speed."""

from __future__ import annotations

import dataclasses
import math

from exoffc_core.gaps import GapRecord


@dataclasses.dataclass
class LoopTiming:
    """Wall-clock figures of the running loop (the scheduler and each tick update them)."""

    overruns: int = 0
    achieved_speed: float = math.nan
    """Plant time over wall time, measured over the last second or more (1 = real time)."""
    realtime: bool = False
    """True when the loop thread got SCHED_FIFO."""
    stalls: GapRecord | None = None
    """The loop's own stalls: wall gaps between tick starts longer than the watchdog time (None: not recorded: a
    simulation only pauses while the host stalls, and a lockstep device waits for its commands)."""
    _last_wall: float | None = None
    _speed_ref: tuple[float, float] | None = None

    def tick(self, wall: float, plant_time: float) -> float:
        """Note a tick that started at ``wall`` [s] with the plant at ``plant_time`` [s]; returns the
        wall time since the previous tick [s] (NaN for the first)."""
        period = math.nan if self._last_wall is None else wall - self._last_wall
        self._last_wall = wall
        if self.stalls is not None:
            self.stalls.event(wall)
        ref = self._speed_ref
        if ref is None or wall - ref[0] >= 1.0:
            if ref is not None:
                self.achieved_speed = (plant_time - ref[1]) / (wall - ref[0])
            self._speed_ref = (wall, plant_time)
        return period
