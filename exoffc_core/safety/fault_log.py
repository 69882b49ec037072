"""The fault log: every fault the supervisor raises, kept for the dashboard and logged off the loop's thread.

``FaultLog.record`` is what the control loop calls on a tick where faults rise. It only counts,
appends to a bounded deque and puts the events on a ``queue.SimpleQueue`` (none of which
blocks), so a slow log handler (a full disk, a stuck network logger) never delays a tick. A
daemon thread, started on the first record, drains the queue into the ``exoffc.safety`` logger:
latching faults at WARNING, limits that engaged (``safety.REPORTED``: torque, rate, range band;
they come and go many times a second while a limit binds) at DEBUG. ``recent`` keeps the
latching events as JSON-friendly dicts, newest last; ``counts`` counts every event by cause.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
from collections import Counter, deque

from exoffc_core.safety.supervise import JOINTS, REPORTED, FaultEvent

log = logging.getLogger("exoffc.safety")

RECENT = 50
"""Events kept for the dashboard."""


def event_dict(event: FaultEvent) -> dict:
    """A fault event as JSON-friendly values (non-finite numbers become None)."""

    def num(x: float | None) -> float | None:
        return None if x is None or not math.isfinite(x) else float(x)

    return {
        "time": event.time,
        "cause": event.cause.name,
        "joint": None if event.joint is None else JOINTS[event.joint],
        "value": num(event.value),
        "limit": num(event.limit),
        "quantity": event.quantity,
        "text": str(event),
    }


class FaultLog:
    """Bounded, non-blocking record of fault events (module docstring)."""

    def __init__(self, logger: logging.Logger = log, keep: int = RECENT) -> None:
        self._logger = logger
        self._recent: deque[dict] = deque(maxlen=keep)
        self._queue: queue.SimpleQueue[FaultEvent | None] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._start_lock = threading.Lock()
        self.recorded = 0
        """Events recorded so far."""
        self.counts: Counter[str] = Counter()
        """Events by cause name."""
        self.write_errors = 0
        """Events the logger failed to write (they stay in ``counts`` and, if latching, ``recent``)."""

    def record(self, events: tuple[FaultEvent, ...]) -> None:
        """Keep and queue ``events`` for logging; never blocks, never raises for a slow logger."""
        if not events:
            return
        if self._thread is None:
            self._start()
        for e in events:
            self.counts[e.cause.name or str(int(e.cause))] += 1  # a single Fault flag always has a name
            if e.cause not in REPORTED:
                self._recent.append(event_dict(e))
            self._queue.put(e)
        self.recorded += len(events)

    def recent(self) -> list[dict]:
        """The last ``keep`` latching events, oldest first."""
        return list(self._recent)

    def close(self) -> None:
        """Let the writer thread finish what is queued and end."""
        with self._start_lock:
            if self._thread is not None:
                self._queue.put(None)
                self._thread = None

    def _start(self) -> None:
        with self._start_lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._drain, name="exoffc-fault-log", daemon=True)
                self._thread.start()

    def _drain(self) -> None:
        while True:
            event = self._queue.get()
            if event is None:
                return
            try:
                if event.cause in REPORTED:
                    self._logger.debug("safety limit engaged: %s", event)
                else:
                    self._logger.warning("safety fault: %s", event)
            except Exception:
                self.write_errors += 1
