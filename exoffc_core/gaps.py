"""Gaps in a stream that should be periodic: how many were longer than a threshold lately, and the longest.

The host link records the gaps between the device's accepted states (``HardwareLink``), the control
loop the gaps between its own ticks (``LoopTiming``): the two figures tell a late device from a
stalled host when a watchdog fires.
"""

from __future__ import annotations

import math
from collections import deque

GAP_WINDOW = 60.0
"""[s] the window of ``GapRecord.summary``."""


class GapRecord:
    """The gaps longer than ``threshold`` [s] between successive events, over the last ``GAP_WINDOW`` seconds."""

    def __init__(self, threshold: float) -> None:
        if not (math.isfinite(threshold) and threshold > 0):
            raise ValueError(f"threshold must be a time > 0 [s], got {threshold!r}")
        self.threshold = float(threshold)
        self.longest = 0.0
        """[s] the longest gap since the record began (whatever its length)."""
        self._last: float | None = None
        self._gaps: deque[tuple[float, float]] = deque()  # (time the gap ended [s], its length [s])

    def event(self, t: float) -> float:
        """An event at ``t`` [s] (monotonic); returns the gap since the previous one [s] (0 for the first)."""
        gap = 0.0 if self._last is None else t - self._last
        self._last = t
        if gap > self.longest:
            self.longest = gap
        if gap > self.threshold:
            self._gaps.append((t, gap))
        self._trim(t)
        return gap

    def restart(self, t: float) -> None:
        """An event at ``t`` [s] whose gap is not this stream's (its observer was away): the next gap counts from it."""
        self._last = t

    def _trim(self, now: float) -> None:
        while self._gaps and self._gaps[0][0] < now - GAP_WINDOW:
            self._gaps.popleft()

    def summary(self, now: float) -> dict:
        """JSON-friendly: the threshold, the number and longest of the gaps over it in the window [ms], the last
        one's length and age, and the longest gap since the start."""
        self._trim(now)
        gaps = self._gaps
        last = gaps[-1] if gaps else None
        return {
            "over_ms": self.threshold * 1e3,
            "window_s": GAP_WINDOW,
            "count": len(gaps),
            "longest_ms": max((g for _, g in gaps), default=0.0) * 1e3,
            "last_ms": None if last is None else last[1] * 1e3,
            "last_ago_s": None if last is None else now - last[0],
            "longest_ever_ms": self.longest * 1e3,
        }


__all__ = ["GAP_WINDOW", "GapRecord"]
