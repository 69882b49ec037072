"""The loop's event log, kept whether or not a recording runs, for readers in any process.

Every event the loop logs (commands with their sender and outcome, faults, arm and disarm, progression and catch
steps, notes and marks) is appended with its sequence number; a reader asks for the events since the number it
has (``ControlLoop.query("events", seq)``) and learns if some were forgotten meanwhile (the journal keeps the
last ``capacity``). Details are made JSON-like when logged, so an event crosses a pipe or reaches a file as it was.
"""

from __future__ import annotations

import dataclasses
import json
import threading
from typing import Any

import numpy as np

CAPACITY = 100_000
"""Events the journal keeps (an hour-long session logs some hundreds)."""


def jsonable(obj: Any) -> Any:
    """``json.dumps``'s ``default``: arrays and numpy scalars as numbers, tuples and sets as lists, dataclasses and
    pydantic models as dicts, anything else as its repr."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if hasattr(obj, "model_dump"):
        return obj.model_dump(mode="json")
    return repr(obj)


def event_record(t: float, kind: str, sender: str, detail: dict | str) -> dict:
    """One event as logged: loop time t [s], what happened, who caused it, and its detail deep-copied as JSON."""
    detail = detail if isinstance(detail, str) else json.loads(json.dumps(detail, default=jsonable))
    return {"t": float(t), "kind": str(kind), "sender": str(sender), "detail": detail}


@dataclasses.dataclass(frozen=True)
class JournalPage:
    """The events from ``first`` to ``next - 1`` (``first`` > the number asked for: the ones between were
    forgotten)."""

    first: int
    events: tuple[dict, ...]

    @property
    def next(self) -> int:
        return self.first + len(self.events)


class EventJournal:
    """The last ``capacity`` events or more (up to twice as many), numbered from 0; one writer (the loop), readers
    on any thread. Appending and reading k events are O(1) and O(k)."""

    def __init__(self, capacity: int = CAPACITY) -> None:
        self._capacity = capacity
        self._events: list[dict] = []
        self._base = 0  # the number of self._events[0]
        self._lock = threading.Lock()

    @property
    def count(self) -> int:
        """Events logged since the start."""
        return self._base + len(self._events)

    def append(self, event: dict) -> None:
        with self._lock:
            self._events.append(event)
            if len(self._events) > 2 * self._capacity:
                drop = len(self._events) - self._capacity
                del self._events[:drop]
                self._base += drop

    def since(self, seq: int) -> JournalPage:
        """The events numbered ``seq`` and later that the journal still holds."""
        with self._lock:
            first = min(max(int(seq), self._base), self.count)
            return JournalPage(first, tuple(self._events[first - self._base :]))
