"""Recording a running loop from outside its process: the rows from its telemetry ring, the events from its journal.

The loop does nothing for it (no copy, no queue, no writer thread in its process): a thread here reads the rows
the ring gained since the last look (``rows_since``, every ``poll_interval``; the ring holds ``history_seconds``,
60 s by default, so a reader held up for less loses nothing) and the events the journal gained (query "events"),
and hands both to a ``Recorder`` whose writer thread puts them on the disk. Rows the ring overwrote before they
were read are counted as dropped; a recording with none dropped has every tick from its first to its last.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Protocol

import numpy as np

from exoffc_core.runtime.event_journal import JournalPage
from exoffc_core.runtime.recording import Recorder
from exoffc_core.runtime.recording_file import RecordingError

log = logging.getLogger(__name__)

POLL_INTERVAL = 0.05
"""[s] between looks at the ring (50 rows at 1 kHz)."""
EVENTS_EVERY = 0.2
"""[s] between looks at the journal (each a query across the pipe)."""
_NOW = 2**62  # a count beyond any ring's: "from now on"


class RecordedLoop(Protocol):
    """What ``LoopRecording`` needs of a loop client (``process.ProcessClient``, ``process.InThreadClient``)."""

    def rows_since(self, start: int) -> tuple[int, np.ndarray]: ...

    def query(self, name: str, *args, timeout: float = 5.0) -> object: ...


class LoopRecording:
    """Records the loop behind ``client`` from ``start()`` to ``stop()`` as ``<directory>/<name>.*``.

    Args:
        client: The loop's client.
        directory, name: As ``Recorder``'s.
        extra_settings: Kept in the sidecar's settings beside the loop's own (the preset's id, the code version).
        poll_interval: [s] between reads of the ring.
        recorder_options: Passed to ``Recorder`` (``min_free_bytes``, ``buffer_rows`` ...).
    """

    def __init__(self, client: RecordedLoop, directory: Path, name: str, extra_settings: dict | None = None, *,
                 poll_interval: float = POLL_INTERVAL, **recorder_options) -> None:  # fmt: skip
        settings = client.query("settings")
        if not isinstance(settings, dict):
            raise RecordingError(f"the loop's settings came back as {type(settings).__name__}")
        self.client = client
        self.recorder = Recorder(Path(directory), name, {**settings, **(extra_settings or {})}, **recorder_options)
        self._poll = poll_interval
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._next_row = 0
        self._next_event = 0
        self._events_due = 0.0
        self.dropped_events = 0
        """Events the journal forgot before they were read."""

    @property
    def running(self) -> bool:
        return self.recorder.running

    @property
    def stop_reason(self) -> str:
        return self.recorder.stop_reason

    def start(self) -> LoopRecording:
        """Open the files (``Recorder.start``'s checks) and record from the loop's next row and next event."""
        self._next_row, _ = self.client.rows_since(_NOW)
        page = self.client.query("events", _NOW)
        self._next_event = page.first if isinstance(page, JournalPage) else 0
        self.recorder.start()
        self._thread = threading.Thread(target=self._run, name=f"loop-recording-{self.recorder.paths.name}",
                                        daemon=True)  # fmt: skip
        self._thread.start()
        return self

    def stop(self) -> None:
        """Read the last rows and events, then finish the files (``Recorder.stop``). Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.recorder.stop()

    def _run(self) -> None:
        try:
            while not self._stop.wait(self._poll) and self.recorder.running:
                self._read()
            if self.recorder.running:
                self._read(events=True)
        except Exception as exc:  # the loop's process gone, a client closed: the files end here, whole
            log.warning("recording %s: the loop cannot be read (%s); the recording ends", self.recorder.paths.name,
                        exc)  # fmt: skip
            self.recorder.stop_itself(f"recording stopped: the loop cannot be read ({exc})")

    def _read(self, events: bool = False) -> None:
        first, rows = self.client.rows_since(self._next_row)
        if first > self._next_row:
            self.recorder.lost(first - self._next_row)
        self.recorder.record_block(rows)
        self._next_row = first + len(rows)
        if events or time.monotonic() >= self._events_due:
            self._events_due = time.monotonic() + EVENTS_EVERY
            page = self.client.query("events", self._next_event)
            if not isinstance(page, JournalPage):
                raise RecordingError(f"the loop's events came back as {type(page).__name__}")
            if page.first > self._next_event:  # in the sidecar's dropped_events too
                self.recorder.lost_events(page.first - self._next_event)
            self.dropped_events += page.first - self._next_event
            for event in page.events:
                self.recorder.logged(event)
            self._next_event = page.next
