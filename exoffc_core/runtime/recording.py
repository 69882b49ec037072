"""Session recording: telemetry rows to CSV plus a JSON sidecar, without blocking the loop.

``<name>.csv`` holds one telemetry row per line (header from ``telemetry.FIELDS``, vector fields
expanded as ``q_0, q_1``; floats as ``repr``, so values, NaN and ±inf come back bit-exact).
``<name>.json`` holds the settings, the field layout, the row counts, the wall times and the event
log on the loop clock (commands with their sender, preset loads, arm/disarm, STOP, faults). It is
written when the recording starts (``stopped_wall`` null: still running or interrupted) and
replaced atomically at ``stop()``.

The loop thread only appends a copy of each row to a bounded deque (O(1), never blocks); a
writer thread drains it. When the deque is full the new row is dropped and counted, so
``rows + dropped_rows`` is every row recorded while the recorder ran.
"""

from __future__ import annotations

import atexit
import collections
import dataclasses
import datetime
import io
import json
import logging
import os
import re
import threading
import time
from pathlib import Path
from typing import Any, Self

import numpy as np

from exoffc_core.errors import ExoffcError
from exoffc_core.runtime.telemetry import FIELDS, OFFSETS, ROW_WIDTH, column
from exoffc_core.user_files import UnreadableFile, parse_json, read_regular_file

log = logging.getLogger(__name__)

FORMAT = "exoffc-recording"
VERSION = 1
SIDECAR_MAX_BYTES = 64 * 2**20
"""A sidecar is read only when at most this long (its events are kept in it: 64 MiB is some 10⁵ of them)."""
CSV_BYTES_PER_VALUE = 32
"""A recorded value takes at most this much of its CSV line: the repr of a float64 (24 characters at most) and its
comma, with margin; a finished recording's CSV is refused when longer than its rows could be."""
UNFINISHED_MAX_BYTES = 8 * 2**30
"""The CSV of a recording that is still running (or was interrupted) is read only up to this (about 1.5 h at 1 kHz)."""
HEADER: tuple[str, ...] = tuple(n if w == 1 else f"{n}_{i}" for n, w in FIELDS for i in range(w))
"""CSV column names, one per float of a telemetry row."""
_BATCH = 32  # rows formatted per GIL hold (~30 µs each with repr)
_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_FIELD = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")


class RecordingError(ExoffcError):
    """A recording cannot be written or read (bad name, existing file, malformed or foreign files)."""


def _jsonable(obj: Any) -> Any:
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


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat()


class Recorder:
    """Records telemetry rows and events of one session.

    Use as ``with Recorder(dir, name, settings) as rec:`` or call ``start()`` / ``stop()``. A recorder
    records once: ``record`` and ``event`` are ignored before ``start()`` and after ``stop()``.

    Args:
        directory: Folder of the files (must exist).
        name: Base name of ``<name>.csv`` / ``<name>.json``, matching ``^[A-Za-z0-9_-]{1,64}$``.
        settings: JSON-serializable settings of the session (gains, patient, plant ...), copied now.
        buffer_rows: Rows the loop may get ahead of the writer before rows are dropped
            (default 60 000: 60 s at 1 kHz, about 40 MB).
        max_events: Events kept; later ones are counted in ``dropped_events``.
        poll_interval: How long the idle writer sleeps before it looks again [s].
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
    ) -> None:
        if not isinstance(name, str) or not _NAME.match(name):
            raise RecordingError(f"recording name must match {_NAME.pattern} (letters, digits, _ and -), got {name!r}")
        directory = Path(directory)
        if not directory.is_dir():
            raise RecordingError(f"recording directory {str(directory)!r} does not exist; create it first")
        if buffer_rows < 1 or max_events < 0 or not poll_interval > 0.0:
            raise RecordingError(
                f"need buffer_rows ≥ 1, max_events ≥ 0, poll_interval > 0 s; got {buffer_rows}, {max_events}, "
                f"{poll_interval}"
            )
        try:
            self._settings = json.loads(json.dumps(settings))
        except (TypeError, ValueError) as exc:
            raise RecordingError(f"settings must be JSON-serializable (dicts, lists, str, numbers): {exc}") from exc
        self.csv_path = directory / f"{name}.csv"
        self.sidecar_path = directory / f"{name}.json"
        self._capacity = buffer_rows
        self._max_events = max_events
        self._poll = poll_interval
        self._pending: collections.deque[np.ndarray] = collections.deque()
        self._events: list[dict] = []
        self._accepting = False
        self._state = "new"  # new → running → stopped
        self._lock = threading.Lock()  # start/stop only; record/event never take it
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._fh: io.TextIOBase | None = None
        self._rows = 0
        self._dropped = 0  # by the loop thread (record)
        self._dropped_late = 0  # by the writer or stop(): rows left behind by a failed write
        self._dropped_events = 0
        self._writer_error: BaseException | None = None
        self._started_wall: str | None = None
        self._stopped_wall: str | None = None

    # -- loop side: O(1), never blocks ---------------------------------------------------------
    def record(self, row: np.ndarray) -> None:
        """Queue a copy of one telemetry row, shape (ROW_WIDTH,); dropped (and counted) if the buffer is full."""
        if not self._accepting:
            return
        if len(self._pending) >= self._capacity or row.shape != (ROW_WIDTH,):
            self._dropped += 1
            return
        self._pending.append(row.copy())

    def event(self, t: float, kind: str, sender: str, detail: dict | str = "") -> None:
        """Log an event on the loop clock.

        Args:
            t: Loop time t of the event [s].
            kind: What happened (e.g. the command class name, ``"preset_load"``, ``"arm"``, ``"STOP"``, a fault).
            sender: Who caused it (the command's sender, ``"loop"`` for faults ...).
            detail: Free text or a JSON-like dict (deep-copied now; non-JSON values are stored as text).
        """
        if not self._accepting:
            return
        if len(self._events) >= self._max_events:
            self._dropped_events += 1
            return
        detail = detail if isinstance(detail, str) else json.loads(json.dumps(detail, default=_jsonable))
        self._events.append({"t": float(t), "kind": str(kind), "sender": str(sender), "detail": detail})

    # -- lifecycle -----------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        """True between ``start()`` and ``stop()``."""
        return self._state == "running"

    @property
    def rows_written(self) -> int:
        """Rows written to the CSV so far."""
        return self._rows

    @property
    def dropped_rows(self) -> int:
        """Rows recorded but not written (buffer full, wrong shape, or a write error)."""
        return self._dropped + self._dropped_late

    @property
    def dropped_events(self) -> int:
        """Events not kept because ``max_events`` was reached."""
        return self._dropped_events

    def start(self) -> Self:
        """Create both files (never overwriting) and start the writer thread."""
        with self._lock:
            if self._state != "new":
                raise RecordingError(f"recorder {self.csv_path.stem!r} was already {self._state}; make a new Recorder")
            for p in (self.csv_path, self.sidecar_path):
                if p.exists():
                    raise RecordingError(f"{str(p)!r} already exists; choose another recording name")
            try:
                self._fh = open(self.csv_path, "x", encoding="utf-8", newline="")
                self._fh.write(",".join(HEADER) + "\n")
                self._fh.flush()
                self._started_wall = _now()
                self._write_sidecar()
            except OSError as exc:
                raise RecordingError(f"cannot create recording {str(self.csv_path)!r}: {exc}") from exc
            self._thread = threading.Thread(target=self._run, name=f"recorder-{self.csv_path.stem}", daemon=True)
            self._thread.start()
            self._state = "running"
            self._accepting = True
            atexit.register(self.stop)
        return self

    def stop(self) -> None:
        """Stop accepting rows, write what is queued, close the CSV and write the final sidecar.

        Idempotent; a no-op before ``start()``. Raises ``RecordingError`` (after closing everything) if a file
        could not be written.
        """
        with self._lock:
            if self._state != "running":
                return
            self._accepting = False
            self._state = "stopped"
            atexit.unregister(self.stop)
            self._wake.set()
            assert self._thread is not None and self._fh is not None
            self._thread.join()
            self._dropped_late += len(self._pending)  # left by a writer that failed
            self._pending.clear()
            self._stopped_wall = _now()
            errors = [] if self._writer_error is None else [self._writer_error]
            try:
                self._fh.close()
            except OSError as exc:
                errors.append(exc)
            try:
                self._write_sidecar()
            except OSError as exc:
                errors.append(exc)
            if errors:
                raise RecordingError(f"recording {str(self.csv_path)!r} is incomplete: {errors[0]}") from errors[0]

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- writer thread -------------------------------------------------------------------------
    def _run(self) -> None:
        pending, fh = self._pending, self._fh
        assert fh is not None
        lines: list[str] = []
        try:
            while True:
                stopping = self._wake.is_set()
                lines = []
                while pending and len(lines) < _BATCH:
                    lines.append(",".join(map(repr, pending.popleft().tolist())) + "\n")
                if lines:
                    fh.write("".join(lines))
                    self._rows += len(lines)
                    if pending:
                        time.sleep(0)  # hand the GIL back to the loop between batches
                    else:  # caught up: let readers (and a crash) see whole lines
                        fh.flush()
                elif stopping:
                    return
                else:
                    self._wake.wait(self._poll)
        except Exception as exc:
            self._dropped_late += len(lines)
            self._writer_error = exc
            log.error("recording %s: writer failed: %s", self.csv_path, exc)

    def _write_sidecar(self) -> None:
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "settings": self._settings,
            "fields": [[n, w] for n, w in FIELDS],
            "rows": self._rows,
            "dropped_rows": self.dropped_rows,
            "dropped_events": self._dropped_events,
            "events": list(self._events),
            "started_wall": self._started_wall,
            "stopped_wall": self._stopped_wall,
        }
        tmp = self.sidecar_path.with_name(self.sidecar_path.name + ".tmp")
        tmp.write_text(json.dumps(meta, indent=1, default=_jsonable), encoding="utf-8")
        os.replace(tmp, self.sidecar_path)


@dataclasses.dataclass(frozen=True)
class Recording:
    """A recording read back (see ``load_recording``)."""

    rows: np.ndarray
    """Telemetry rows, shape (N, ROW_WIDTH), read-only."""
    settings: dict
    """The settings given to the ``Recorder``."""
    events: list
    """Event log: dicts with t [s] (loop clock), kind, sender, detail; in recording order."""
    meta: dict
    """The rest of the sidecar: format, version, fields, rows, dropped_rows, started_wall, stopped_wall ...,
    and what reading it in this version's layout did: ``missing_fields`` (this version's fields the file
    lacks: NaN in ``rows``) and ``extra_fields`` (the file's fields this version does not know: ``extra``)."""
    extra: dict = dataclasses.field(default_factory=dict)
    """The file's fields this version's telemetry does not have (or has at another width), by name:
    shape (N,) or (N, w), read-only. Nothing the file holds is lost on reading."""

    def column(self, name: str) -> np.ndarray:
        """One telemetry field over the recording: shape (N,) for scalars, (N, w) for vectors."""
        if name not in {n for n, _ in FIELDS}:
            raise RecordingError(f"no telemetry field {name!r}; fields are {', '.join(n for n, _ in FIELDS)}")
        return column(self.rows, name)


def load_recording(csv_path: str | Path) -> Recording:
    """Read ``<name>.csv`` and its sidecar ``<name>.json``.

    A recording whose sidecar has no ``stopped_wall`` (still running, or interrupted) loads the
    complete lines written so far; a finished one must hold exactly ``rows`` lines.

    The file is read by its own sidecar's field list, then put in this version's layout
    (``telemetry.FIELDS``): a recording made before a change of the telemetry still loads, a field it
    lacks reading as NaN, a field it has that this version does not know kept in ``extra``.

    Raises:
        RecordingError: missing file or sidecar, malformed sidecar (its fields too), other format or
            version, a CSV header that differs from the sidecar's fields, bad rows.
    """
    csv_path = Path(csv_path)
    sidecar = csv_path.with_suffix(".json")
    if not csv_path.exists():
        raise RecordingError(f"no recording file {str(csv_path)!r}")
    if not sidecar.exists():
        raise RecordingError(f"sidecar {str(sidecar)!r} is missing; a recording is <name>.csv plus <name>.json")
    try:  # a regular file only, capped, JSON bounded in depth with no key twice (``user_files``)
        meta = parse_json(read_regular_file(sidecar, SIDECAR_MAX_BYTES), str(sidecar))
    except UnreadableFile as exc:
        raise RecordingError(f"sidecar {exc}" if "not valid JSON" in str(exc) else str(exc)) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise RecordingError(f"sidecar {str(sidecar)!r} has format {got!r}, expected {FORMAT!r}")
    if meta.get("version") != VERSION:
        raise RecordingError(
            f"recording {str(csv_path)!r} has version {meta.get('version')!r}; this exoffc reads version {VERSION}"
        )
    own = _own_layout(meta.get("fields"), sidecar)
    own_header = [n if w == 1 else f"{n}_{i}" for n, w in own for i in range(w)]
    width = len(own_header)
    for key in ("settings", "events", "rows"):
        if key not in meta:
            raise RecordingError(f"sidecar {str(sidecar)!r} lacks {key!r}")
    rows_said = meta["rows"]
    finished = meta.get("stopped_wall") is not None
    # A finished recording's CSV is no longer than its rows of repr'd floats can be; an unfinished one is capped.
    if finished and isinstance(rows_said, int) and not isinstance(rows_said, bool) and rows_said >= 0:
        cap = len(",".join(own_header)) + 2 + rows_said * (width * CSV_BYTES_PER_VALUE + 1)
    else:
        cap = UNFINISHED_MAX_BYTES
    try:
        text = read_regular_file(csv_path, cap).decode("utf-8")
    except UnreadableFile as exc:
        raise RecordingError(str(exc)) from None
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{str(csv_path)!r} is not UTF-8 text: {exc}") from None
    first, _, body = text.partition("\n")
    header = first.rstrip("\r").split(",")
    if header != own_header:
        bad = next((i for i, (a, b) in enumerate(zip(header, own_header)) if a != b),
                   min(len(header), width))  # fmt: skip
        got = header[bad] if bad < len(header) else "<end of line>"
        want = own_header[bad] if bad < width else "<end of line>"
        raise RecordingError(
            f"CSV header of {str(csv_path)!r} does not match its sidecar's fields: column {bad} is {got!r}, "
            f"expected {want!r} ({len(header)} columns, expected {width})"
        )
    lines = body.split("\n")
    # The last element is "" after a final newline, or a partial line of an interrupted recording.
    if lines and (lines[-1] == "" or not finished):
        lines.pop()
    try:
        stored = np.loadtxt(lines, delimiter=",", ndmin=2) if lines else np.empty((0, width))
    except ValueError as exc:
        raise RecordingError(f"bad row in {str(csv_path)!r}: {exc}") from exc
    if stored.shape[1] != width:
        raise RecordingError(f"rows of {str(csv_path)!r} have {stored.shape[1]} values, expected {width}")
    if finished and stored.shape[0] != meta["rows"]:
        raise RecordingError(
            f"{str(csv_path)!r} holds {stored.shape[0]} rows but its sidecar says {meta['rows']}; the file is truncated"
        )
    rows, missing, extra = _to_this_layout(stored, own)
    meta["missing_fields"], meta["extra_fields"] = missing, sorted(extra)
    rows.setflags(write=False)
    for v in extra.values():
        v.setflags(write=False)
    settings, events = meta.pop("settings"), meta.pop("events")
    return Recording(rows=rows, settings=settings, events=events, meta=meta, extra=extra)


def _own_layout(fields: Any, sidecar: Path) -> list[tuple[str, int]]:
    # The recording's own telemetry layout, as its sidecar states it: [[name, width], ...].
    ok = isinstance(fields, list) and len(fields) > 0
    out: list[tuple[str, int]] = []
    for item in fields if ok else ():
        if not (isinstance(item, list) and len(item) == 2 and isinstance(item[0], str) and type(item[1]) is int
                and item[1] >= 1 and _FIELD.match(item[0])):  # fmt: skip
            ok = False
            break
        out.append((item[0], item[1]))
    if not ok or len({n for n, _ in out}) != len(out):
        raise RecordingError(f"sidecar {str(sidecar)!r} has no valid 'fields' (a list of [name, width], names unique)")
    return out


def _to_this_layout(stored: np.ndarray, own: list[tuple[str, int]]) -> tuple[np.ndarray, list[str], dict]:
    # Rows in this version's layout: each field the file has, copied; each it lacks (or has at another width),
    # NaN; the file's fields this version does not know are returned apart, by name.
    at, i = {}, 0
    for name, w in own:
        at[name] = (i, w)
        i += w
    rows = np.full((stored.shape[0], ROW_WIDTH), np.nan)
    missing = []
    for name, w in FIELDS:
        hit = at.get(name)
        if hit is None or hit[1] != w:
            missing.append(name)
            continue
        rows[:, OFFSETS[name]] = stored[:, hit[0] : hit[0] + w]
    known = {n: w for n, w in FIELDS}
    extra = {n: stored[:, j : j + w].reshape(-1) if w == 1 else stored[:, j : j + w].copy()
             for n, (j, w) in at.items() if known.get(n) != w}  # fmt: skip
    return rows, missing, extra
