"""Session recording: telemetry rows as binary, the event log as it happens, without blocking the loop.

The files are ``recording_file``'s (``<name>.rows``, ``<name>.events.jsonl``, ``<name>.json``). Rows come in
two ways: one at a time from the loop's own thread (``record``: a copy appended to a bounded deque, O(1), never
blocking; the ``StartRecording`` command), or a block at a time from a reader of the loop's telemetry ring outside
the loop's process (``record_block``, ``loop_recording.LoopRecording``: the dashboard's). A writer thread drains
the deque in batches of raw bytes (joining 512 rows holds the GIL some 0.1 ms, where formatting 32 rows as text
held it ~1 ms). When the deque is full new rows are dropped and counted, so ``rows + dropped_rows`` is every row
recorded while the recorder ran.

**Disk space.** A recording starts only with ``min_free_bytes`` free on its folder's disk, and the writer looks
again every ``disk_check_interval``: below it, or on any write error (a full disk's ENOSPC), the recorder stops
itself: it keeps the whole rows and complete event lines written so far (a row cut short is cut off), writes the
final sidecar with the ``stop_reason`` (in the room it held from the start, ``RESERVE_BYTES``), and logs a
warning. The loop is never stopped or slowed by it; its status shows the reason. Nothing is ever overwritten: the
files are created exclusively.
"""

from __future__ import annotations

import atexit
import collections
import datetime
import json
import logging
import os
import re
import shutil
import threading
import time
from pathlib import Path
from typing import Self

import numpy as np

from exoffc_core.runtime.event_journal import event_record, jsonable
from exoffc_core.runtime.recording_file import (
    DTYPE,
    FORMAT,
    ROW_BYTES,
    VERSION,
    RecordingError,
    RecordingPaths,
)
from exoffc_core.runtime.telemetry import FIELDS, ROW_WIDTH

log = logging.getLogger(__name__)

MIN_FREE_BYTES = 512 * 2**20
"""Disk space a recording leaves free [bytes]: 512 MiB, some 18 minutes of rows at 1 kHz."""
DISK_CHECK_INTERVAL = 1.0
"""[s] between the writer's looks at the free disk space (at 1 kHz a second of rows is 480 kB)."""
RESERVE_BYTES = 256 * 2**10
"""[bytes] held on the disk from the start (``.<name>.reserve``) and given back for the final sidecar, so that a
recording the full disk stopped still says so."""
_BATCH = 512  # rows joined and written per system call
_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def _write(fd: int, data: bytes | memoryview) -> int:
    """The recorder's one way to the disk (``os.write``); the tests inject a full disk here."""
    return os.write(fd, data)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[_write(fd, view) :]


def _free_bytes(folder: Path) -> int:
    """Free space on ``folder``'s disk for an unprivileged writer [bytes] (the tests inject a filling disk here)."""
    return shutil.disk_usage(folder).free


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat()


def _mib(n: float) -> str:
    return f"{n / 2**20:.0f} MiB"


class _DiskLow(Exception):
    pass


class Recorder:
    """Records telemetry rows and events of one session.

    Use as ``with Recorder(dir, name, settings) as rec:`` or call ``start()`` / ``stop()``. A recorder
    records once: ``record`` and ``event`` are ignored before ``start()`` and after it stops.

    Args:
        directory: Folder of the files (must exist).
        name: Base name of the files, matching ``^[A-Za-z0-9_-]{1,64}$``.
        settings: JSON-serializable settings of the session (gains, patient, plant ...), copied now.
        buffer_rows: Rows the loop may get ahead of the writer before rows are dropped
            (default 60 000: 60 s at 1 kHz, about 30 MB).
        max_events: Events kept; later ones are counted in ``dropped_events``.
        poll_interval: How long the idle writer sleeps before it looks again [s].
        min_free_bytes: Disk space the recording leaves free (module docstring) [bytes].
        disk_check_interval: [s] between looks at the free space.
    """

    def __init__(
        self,
        directory: Path,
        name: str,
        settings: dict,
        *,
        buffer_rows: int = 60_000,
        max_events: int = 1_000_000,
        poll_interval: float = 0.005,
        min_free_bytes: int = MIN_FREE_BYTES,
        disk_check_interval: float = DISK_CHECK_INTERVAL,
    ) -> None:
        if not isinstance(name, str) or not _NAME.match(name):
            raise RecordingError(f"recording name must match {_NAME.pattern} (letters, digits, _ and -), got {name!r}")
        directory = Path(directory)
        if not directory.is_dir():
            raise RecordingError(f"recording directory {str(directory)!r} does not exist; create it first")
        if buffer_rows < 1 or max_events < 0 or not poll_interval > 0.0 or min_free_bytes < 0 \
                or not disk_check_interval > 0.0:  # fmt: skip
            raise RecordingError(
                f"need buffer_rows ≥ 1, max_events ≥ 0, poll_interval > 0 s, min_free_bytes ≥ 0, "
                f"disk_check_interval > 0 s; got {buffer_rows}, {max_events}, {poll_interval}, {min_free_bytes}, "
                f"{disk_check_interval}"
            )
        try:
            self._settings = json.loads(json.dumps(settings))
        except (TypeError, ValueError) as exc:
            raise RecordingError(f"settings must be JSON-serializable (dicts, lists, str, numbers): {exc}") from exc
        self.directory = directory
        self.paths = RecordingPaths.of(directory, name)
        self._reserve = directory / f".{name}.reserve"
        self._capacity = buffer_rows
        self._max_events = max_events
        self._poll = poll_interval
        self._min_free = min_free_bytes
        self._check_every = disk_check_interval
        self._pending: collections.deque[np.ndarray] = collections.deque()  # rows (ROW_WIDTH,) or blocks (k, ROW_WIDTH)
        self._queued_in = 0  # rows queued, counted by the loop's side only
        self._queued_out = 0  # rows taken off the queue, counted by the writer only
        self._events: list[dict] = []
        self._events_written = 0
        self._accepting = False
        self._state = "new"  # new → running → stopped
        self._lock = threading.Lock()  # start/stop only; record/event never take it
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._rows_fd = -1
        self._events_fd = -1
        self._rows_bytes = 0
        self._dropped = 0  # by the loop thread (record)
        self._dropped_late = 0  # by the writer: rows it could not write
        self._dropped_events = 0
        self._errors: list[BaseException] = []
        self._started_wall: str | None = None
        self._stopped_wall: str | None = None
        self.stop_reason = ""
        """Why the recorder stopped itself (low disk space, a write error); "" otherwise."""

    # -- loop side: O(1), never blocks ---------------------------------------------------------
    def record(self, row: np.ndarray) -> None:
        """Queue a copy of one telemetry row, shape (ROW_WIDTH,); dropped (and counted) if the buffer is full."""
        if not self._accepting:
            return
        if self._queued_in - self._queued_out >= self._capacity or row.shape != (ROW_WIDTH,):
            self._dropped += 1
            return
        self._pending.append(row.copy())
        self._queued_in += 1

    def event(self, t: float, kind: str, sender: str, detail: dict | str = "") -> None:
        """Log an event on the loop clock.

        Args:
            t: Loop time t of the event [s].
            kind: What happened (e.g. the command class name, ``"preset_load"``, ``"arm"``, ``"STOP"``, a fault).
            sender: Who caused it (the command's sender, ``"loop"`` for faults ...).
            detail: Free text or a JSON-like dict (deep-copied now; non-JSON values are stored as text).
        """
        if self._accepting:
            self.logged(event_record(t, kind, sender, detail))

    def logged(self, event: dict) -> None:
        """Keep an event already made by ``event_journal.event_record`` (a loop's journal, read from outside)."""
        if not self._accepting:
            return
        if len(self._events) >= self._max_events:
            self._dropped_events += 1
            return
        self._events.append(event)

    def lost_events(self, events: int) -> None:
        """Count ``events`` events that never reached the recorder (a journal that forgot them first)."""
        self._dropped_events += events

    def lost(self, rows: int) -> None:
        """Count ``rows`` rows that never reached the recorder (a reader that fell behind its source)."""
        self._dropped += rows

    def record_block(self, rows: np.ndarray) -> None:
        """Queue a copy of consecutive rows, shape (k, ROW_WIDTH), as ``record`` does one."""
        if not self._accepting or len(rows) == 0:
            return
        if self._queued_in - self._queued_out + len(rows) > self._capacity or rows.ndim != 2 \
                or rows.shape[1] != ROW_WIDTH:  # fmt: skip
            self._dropped += len(rows)
            return
        self._pending.append(np.array(rows, dtype=np.float64))
        self._queued_in += len(rows)

    # -- lifecycle -----------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        """True from ``start()`` until it stops (``stop()``, or by itself: ``stop_reason``)."""
        return self._state == "running"

    @property
    def rows_written(self) -> int:
        """Whole rows written to the disk so far."""
        return self._rows_bytes // ROW_BYTES

    @property
    def dropped_rows(self) -> int:
        """Rows recorded but not written (buffer full, wrong shape, or a write error)."""
        return self._dropped + self._dropped_late

    @property
    def dropped_events(self) -> int:
        """Events not kept because ``max_events`` was reached."""
        return self._dropped_events

    @property
    def rows_path(self) -> Path:
        return self.paths.rows

    @property
    def sidecar_path(self) -> Path:
        return self.paths.sidecar

    def start(self) -> Self:
        """Create the files (never overwriting; refused without ``min_free_bytes`` free) and start the writer."""
        with self._lock:
            if self._state != "new":
                raise RecordingError(f"recorder {self.paths.name!r} was already {self._state}; make a new Recorder")
            taken = self.paths.existing()
            if taken:
                raise RecordingError(f"{str(taken[0])!r} already exists; choose another recording name")
            free = _free_bytes(self.directory)
            if free < self._min_free:
                raise RecordingError(
                    f"only {_mib(free)} free on the disk of {str(self.directory)!r}, below the {_mib(self._min_free)} "
                    f"a recording keeps free: free some space or record elsewhere"
                )
            created: list[Path] = []
            try:
                flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC
                self._rows_fd = os.open(self.paths.rows, flags, 0o644)
                created.append(self.paths.rows)
                self._events_fd = os.open(self.paths.events, flags | os.O_APPEND, 0o644)
                created.append(self.paths.events)
                self._started_wall = _now()
                self._write_sidecar(exclusive=True)
                created.append(self.paths.sidecar)
                self._hold_reserve()
            except OSError as exc:
                self._close_files()
                for p in (*created, self._reserve):
                    p.unlink(missing_ok=True)
                raise RecordingError(f"cannot create recording {str(self.paths.rows)!r}: {exc}") from exc
            self._thread = threading.Thread(target=self._run, name=f"recorder-{self.paths.name}", daemon=True)
            self._state = "running"
            self._accepting = True
            self._thread.start()
            atexit.register(self.stop)
        return self

    def stop(self) -> None:
        """Stop accepting rows, write what is queued and the final sidecar.

        Idempotent; a no-op before ``start()``. Raises ``RecordingError`` (after closing everything) if the
        writer failed in an unexpected way or the final sidecar could not be written; a recorder that stopped
        itself for want of disk space does not raise (its files are whole; ``stop_reason`` says why).
        """
        with self._lock:
            if self._thread is None or self._state == "new":
                return
            self._accepting = False
            atexit.unregister(self.stop)
            self._wake.set()
            self._thread.join()
            errors, self._errors = self._errors, []
            if errors:
                raise RecordingError(f"recording {str(self.paths.rows)!r} is incomplete: {errors[0]}") from errors[0]

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- writer thread -------------------------------------------------------------------------
    def _run(self) -> None:
        pending = self._pending
        next_check = time.monotonic() + self._check_every
        try:
            while True:
                stopping = self._wake.is_set()
                batch: list[np.ndarray] = []
                n = 0
                while pending and n < _BATCH:
                    batch.append(pending.popleft())
                    n += 1 if batch[-1].ndim == 1 else len(batch[-1])
                self._queued_out += n
                if n:
                    self._write_rows(batch, n)
                self._write_events()
                if time.monotonic() >= next_check:
                    next_check = time.monotonic() + self._check_every
                    free = _free_bytes(self.directory)
                    if free < self._min_free:
                        raise _DiskLow(f"disk space low ({_mib(free)} free, below the {_mib(self._min_free)} kept "
                                       f"free)")  # fmt: skip
                if n >= _BATCH:
                    time.sleep(0)  # hand the GIL back to the loop between batches
                elif n == 0 and stopping:
                    break
                elif n == 0:
                    self._wake.wait(self._poll)
        except (OSError, _DiskLow) as exc:
            why = f"{exc.strerror or exc}" if isinstance(exc, OSError) else str(exc)
            self.stop_itself(f"recording stopped: {why}; the rows and events up to then are kept")
        except Exception as exc:
            self._errors.append(exc)
            self.stop_itself(f"recording stopped: the writer failed ({type(exc).__name__}: {exc})")
            log.exception("recording %s: writer failed", self.paths.rows)
        self._finish()

    def _write_rows(self, rows: list[np.ndarray], n: int) -> None:
        data = memoryview(b"".join([r.tobytes() for r in rows]))
        whole_before = self._rows_bytes // ROW_BYTES
        try:
            while data:
                k = _write(self._rows_fd, data)
                self._rows_bytes += k
                data = data[k:]
        except OSError:
            self._dropped_late += n - (self._rows_bytes // ROW_BYTES - whole_before)
            raise

    def _write_events(self) -> None:
        k = len(self._events)
        if k == self._events_written:
            return
        text = "".join(json.dumps(e, default=jsonable) + "\n" for e in self._events[self._events_written : k])
        _write_all(self._events_fd, text.encode("utf-8"))
        self._events_written = k

    def stop_itself(self, reason: str) -> None:
        """Take no more rows or events and have the writer finish the files; ``reason`` is kept and logged."""
        self._accepting = False
        self.stop_reason = reason
        log.warning("%s: %s", self.paths.rows, reason)
        self._wake.set()

    def _finish(self) -> None:
        # The writer's last work, whatever ended it: no row cut short, the queue counted, the final sidecar.
        self._accepting = False
        self._dropped_late += self._queued_in - self._queued_out
        self._queued_out = self._queued_in
        self._pending.clear()
        whole = self.rows_written * ROW_BYTES
        try:
            if self._rows_bytes != whole:
                os.ftruncate(self._rows_fd, whole)
                self._rows_bytes = whole
            self._write_events()
        except OSError as exc:
            if not self.stop_reason:
                self.stop_itself(f"recording stopped: {exc.strerror}; the rows and events up to then are kept")
        self._close_files()
        self._stopped_wall = _now()
        atexit.unregister(self.stop)
        try:
            self._reserve.unlink(missing_ok=True)
            self._write_sidecar()
        except OSError as exc:  # the first sidecar stays: the recording reads as cut short, its files whole
            self._errors.append(exc)
            log.error("recording %s: the final sidecar could not be written: %s", self.paths.sidecar, exc)
        self._state = "stopped"

    def _hold_reserve(self) -> None:
        fd = os.open(self._reserve, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o600)
        try:
            _write_all(fd, bytes(RESERVE_BYTES))
            os.fsync(fd)
        finally:
            os.close(fd)

    def _close_files(self) -> None:
        for fd in (self._rows_fd, self._events_fd):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError as exc:
                    self._errors.append(exc)
        self._rows_fd = self._events_fd = -1

    def _write_sidecar(self, exclusive: bool = False) -> None:
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "settings": self._settings,
            "fields": [[n, w] for n, w in FIELDS],
            "dtype": DTYPE,
            "row_width": ROW_WIDTH,
            "rows": self.rows_written,
            "dropped_rows": self.dropped_rows,
            "dropped_events": self._dropped_events,
            "started_wall": self._started_wall,
            "stopped_wall": self._stopped_wall,
            "stop_reason": self.stop_reason,
        }
        if self._stopped_wall is not None:  # the event lines hold the first events_in_file; the rest (a full disk)
            meta["events_in_file"] = self._events_written
            meta["events"] = self._events[self._events_written :]
        data = json.dumps(meta, indent=1, default=jsonable).encode("utf-8")
        target = self.paths.sidecar
        tmp = target.with_name(f".{target.name}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
            try:
                _write_all(fd, data)
                os.fsync(fd)
            finally:
                os.close(fd)
            if exclusive:
                os.link(tmp, target)  # fails if it appeared meanwhile: never overwrites
            else:
                os.replace(tmp, target)
        finally:
            tmp.unlink(missing_ok=True)
