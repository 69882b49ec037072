"""Link quality of the hardware link over a sliding window: rate, loss, round-trip latency, jitter.

Round trips are timed on the host's clock alone: each state frame echoes the host timestamp of
the last command the device accepted, so latency = arrival − echoed timestamp, taken once per
newly echoed command. Loss is counted the way each device mode allows:

- lockstep (one state per command): commands sent (long enough ago) that no accepted state echoes;
- free-running (one state per device tick): device sequence numbers that never arrived, over
  those that did plus those.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from exoffc_core.hardware import protocol as hp

__all__ = ["QUALITY_WINDOW", "LinkQuality", "QualityMeter"]

QUALITY_WINDOW = 1.0
"""[s] window of ``quality()``."""


@dataclasses.dataclass(frozen=True, slots=True)
class LinkQuality:
    """The link over the last ``QUALITY_WINDOW`` second."""

    rate_hz: float
    """Accepted states per second."""
    loss_pct: float
    """Frames lost [%] (the module docstring says how, per mode)."""
    latency_ms: float
    """Mean round trip, host send → accepted state echoing it [ms] (nan: none measured)."""
    latency_p99_ms: float
    """99th percentile of the round trip [ms] (nan: none measured)."""
    jitter_ms: float
    """Mean |difference| of successive round trips [ms] (RFC 3550 style; nan: none measured)."""
    sent: int
    """Frames sent in the window."""
    accepted: int
    """States accepted in the window."""


class QualityMeter:
    """Records sends, accepted states and echoes with their host times; ``quality`` summarizes a window.

    Args:
        lockstep: The device's mode (it decides how loss is counted).
        settle: [s] a command younger than this is not yet counted as lost (the host's state timeout).
    """

    def __init__(self, lockstep: bool, settle: float) -> None:
        self.lockstep = lockstep
        self.settle = settle
        self._sends: deque[list] = deque()  # [time, seq, answered]; seqs consecutive
        self._accepts: deque[tuple[float, int]] = deque()  # (time, device frames missing before it)
        self._lat: deque[tuple[float, float]] = deque()  # (time, round trip [s])

    def sent(self, t: float, seq: int) -> None:
        self._sends.append([t, seq, False])

    def accepted(self, t: float, gap: int) -> None:
        self._accepts.append((t, gap))

    def echoed(self, t: float, seq: int, round_trip: float) -> None:
        """An accepted state echoed command ``seq`` for the first time, ``round_trip`` [s] after it was sent."""
        self._lat.append((t, round_trip))
        if self._sends:
            i = (seq - self._sends[0][1]) % hp.SEQ_MODULUS  # consecutive seqs: O(1)
            if i < len(self._sends):
                self._sends[i][2] = True

    def trim(self, now: float) -> None:
        lo = now - QUALITY_WINDOW - 2.0 * self.settle - 0.1
        for q in (self._sends, self._accepts, self._lat):
            while q and q[0][0] < lo:
                q.popleft()

    def quality(self, now: float) -> LinkQuality:
        self.trim(now)
        lo = now - QUALITY_WINDOW
        accepts = [gap for t, gap in self._accepts if lo <= t <= now]
        sent = sum(1 for s in self._sends if lo <= s[0] <= now)
        if self.lockstep:
            due = [s[2] for s in self._sends if lo <= s[0] <= now - self.settle]
            loss = 100.0 * due.count(False) / len(due) if due else 0.0
        else:
            missing = sum(accepts)
            loss = 100.0 * missing / (missing + len(accepts)) if accepts else 0.0
        lat = np.array([x for t, x in self._lat if lo <= t <= now])
        if lat.size:
            mean, p99 = float(lat.mean()) * 1e3, float(np.percentile(lat, 99)) * 1e3
            jitter = float(np.mean(np.abs(np.diff(lat)))) * 1e3 if lat.size > 1 else 0.0
        else:
            mean = p99 = jitter = math.nan
        return LinkQuality(len(accepts) / QUALITY_WINDOW, loss, mean, p99, jitter, sent, len(accepts))
