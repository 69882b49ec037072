"""A session recording's files, and reading one back without loading it whole.

A recording named ``<name>`` is three files in one folder:

- ``<name>.rows``: the telemetry rows, raw little-endian float64, ``row_width`` values per row (the layout the
  sidecar's ``fields`` give, in ``telemetry.FIELDS`` order), no header. Values, NaN and ±inf are kept bit-exact;
  480 bytes a row, 1.7 GB an hour at 1 kHz (a row as CSV text was some 1.2 kB).
- ``<name>.events.jsonl``: the event log, one JSON object a line, appended as the session goes (so a recording
  cut short by a crash or a full disk keeps its events up to then).
- ``<name>.json``, the sidecar: format, version, settings, fields, counts, wall times, ``stop_reason``; written at
  the start and replaced atomically at the end, when it also says how many events the event lines hold
  (``events_in_file``) and holds those that did not reach them (``events``: a full disk).

A finished recording (``stopped_wall`` set) must hold exactly the rows its sidecar says; an unfinished one (still
running, or cut short) loads its whole rows and its complete event lines. Rows are read by ``numpy.memmap``: a
report or an export streams them from disk. Version 1 recordings (``<name>.csv`` with the sidecar, rows as text)
still load.
"""

from __future__ import annotations

import dataclasses
import json
import os
import stat
from pathlib import Path
from typing import Any

import numpy as np

from exoffc_core.errors import ExoffcError
from exoffc_core.runtime.telemetry import FIELDS, OFFSETS, ROW_WIDTH, column
from exoffc_core.user_files import UnreadableFile, parse_json, read_regular_file

FORMAT = "exoffc-recording"
VERSION = 2
READABLE_VERSIONS = (1, 2)
DTYPE = "<f8"
ROW_BYTES = ROW_WIDTH * 8
SIDECAR_MAX_BYTES = 64 * 2**20
"""A sidecar is read only when at most this long (its events are kept in it: 64 MiB is some 10⁵ of them)."""
EVENTS_MAX_BYTES = 256 * 2**20
"""An unfinished recording's event lines are read only up to this."""
CSV_BYTES_PER_VALUE = 32
"""Version 1: a value takes at most this much of its CSV line (a float64's repr and its comma, with margin)."""
UNFINISHED_CSV_MAX_BYTES = 8 * 2**30
"""Version 1: the CSV of an unfinished recording is read only up to this."""
HEADER: tuple[str, ...] = tuple(n if w == 1 else f"{n}_{i}" for n, w in FIELDS for i in range(w))
"""CSV column names, one per float of a telemetry row (version 1 files, the CSV export)."""
_FIELD_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")


class RecordingError(ExoffcError):
    """A recording cannot be written or read (bad name, existing file, malformed or foreign files, no disk space)."""


@dataclasses.dataclass(frozen=True)
class RecordingPaths:
    """The files of the recording ``<folder>/<name>``."""

    sidecar: Path
    rows: Path
    events: Path
    csv: Path
    """Version 1's rows (text)."""

    @classmethod
    def of(cls, folder: Path, name: str) -> RecordingPaths:
        folder = Path(folder)
        return cls(folder / f"{name}.json", folder / f"{name}.rows", folder / f"{name}.events.jsonl",
                   folder / f"{name}.csv")  # fmt: skip

    @property
    def name(self) -> str:
        return self.sidecar.stem

    def existing(self) -> list[Path]:
        return [p for p in (self.sidecar, self.rows, self.events, self.csv) if p.exists()]


def find_recording(target: str | Path) -> RecordingPaths:
    """The recording ``target`` names: any of its files (``.json``, ``.rows``, ``.events.jsonl``, a version 1
    ``.csv``), or a folder holding exactly one recording."""
    target = Path(target)
    if target.is_dir():
        found = sorted(p for p in target.glob("*.json") if _is_recording_sidecar(p))
        if len(found) != 1:
            names = ", ".join(p.name for p in found) or "none"
            raise RecordingError(f"{str(target)!r} must hold exactly one recording (<name>.json with its rows); "
                                 f"found {names}")  # fmt: skip
        return RecordingPaths.of(target, found[0].stem)
    name = target.name
    for suffix in (".events.jsonl", ".json", ".rows", ".csv"):
        if name.endswith(suffix):
            return RecordingPaths.of(target.parent, name[: -len(suffix)])
    raise RecordingError(f"{str(target)!r} is not a recording's file (<name>.json, .rows or .csv) nor a folder")


def _is_recording_sidecar(path: Path) -> bool:
    # A sidecar is <name>.json beside its rows (<name>.rows, or version 1's <name>.csv).
    return path.with_suffix(".rows").is_file() or path.with_suffix(".csv").is_file()


@dataclasses.dataclass(frozen=True)
class Recording:
    """A recording read back (see ``load_recording``)."""

    rows: np.ndarray
    """Telemetry rows, shape (N, ROW_WIDTH), read-only (mapped from the file when its layout is this version's)."""
    settings: dict
    """The settings given to the ``Recorder``."""
    events: list
    """Event log: dicts with t [s] (loop clock), kind, sender, detail; in recording order."""
    meta: dict
    """The rest of the sidecar: format, version, fields, rows, dropped_rows, started_wall, stopped_wall,
    stop_reason ..., and what reading it in this version's layout did: ``missing_fields`` (this version's fields
    the file lacks: NaN in ``rows``) and ``extra_fields`` (the file's fields this version does not know: ``extra``)."""
    extra: dict = dataclasses.field(default_factory=dict)
    """The file's fields this version's telemetry does not have (or has at another width), by name:
    shape (N,) or (N, w), read-only. Nothing the file holds is lost on reading."""
    paths: RecordingPaths | None = None

    def column(self, name: str) -> np.ndarray:
        """One telemetry field over the recording: shape (N,) for scalars, (N, w) for vectors."""
        if name not in OFFSETS:
            raise RecordingError(f"no telemetry field {name!r}; fields are {', '.join(n for n, _ in FIELDS)}")
        return column(self.rows, name)

    @property
    def finished(self) -> bool:
        """The recorder stopped and wrote its final sidecar (else: still running, or cut short)."""
        return self.meta.get("stopped_wall") is not None


def load_recording(target: str | Path) -> Recording:
    """Read the recording ``target`` names (``find_recording``).

    The rows are read by the sidecar's own field list, then put in this version's layout (``telemetry.FIELDS``):
    a recording made before a change of the telemetry still loads, a field it lacks reading as NaN, a field it
    has that this version does not know kept in ``extra``.

    Raises:
        RecordingError: missing rows or sidecar, malformed sidecar (its fields too), other format or version,
            a file that is not a regular file, rows that do not match the sidecar.
    """
    paths = find_recording(target)
    if not paths.sidecar.exists():
        raise RecordingError(f"sidecar {str(paths.sidecar)!r} is missing; a recording is <name>.json with its rows")
    try:  # a regular file only, capped, JSON bounded in depth with no key twice (``user_files``)
        meta = parse_json(read_regular_file(paths.sidecar, SIDECAR_MAX_BYTES), str(paths.sidecar))
    except UnreadableFile as exc:
        raise RecordingError(f"sidecar {exc}" if "not valid JSON" in str(exc) else str(exc)) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise RecordingError(f"sidecar {str(paths.sidecar)!r} has format {got!r}, expected {FORMAT!r}")
    version = meta.get("version")
    if version not in READABLE_VERSIONS or isinstance(version, bool):
        raise RecordingError(f"recording {str(paths.sidecar)!r} has version {version!r}; this exoffc reads versions "
                             f"{', '.join(map(str, READABLE_VERSIONS))}")  # fmt: skip
    own = _own_layout(meta.get("fields"), paths.sidecar)
    for key in ("settings", "rows"):
        if key not in meta:
            raise RecordingError(f"sidecar {str(paths.sidecar)!r} lacks {key!r}")
    rows_said = meta["rows"]
    if not (isinstance(rows_said, int) and not isinstance(rows_said, bool) and rows_said >= 0):
        raise RecordingError(f"sidecar {str(paths.sidecar)!r} has rows = {rows_said!r}, not a count")
    finished = meta.get("stopped_wall") is not None
    read = _read_rows if version == 2 else _read_csv
    stored = read(paths.rows if version == 2 else paths.csv, own, rows_said, finished)
    events = _events(meta, paths, finished)
    missing: list[str] = []
    extra: dict[str, np.ndarray] = {}
    if list(own) == list(FIELDS):
        rows = stored
    else:
        rows, missing, extra = _to_this_layout(stored, own)
    meta["missing_fields"], meta["extra_fields"] = missing, sorted(extra)
    if rows.flags.writeable:
        rows.setflags(write=False)
    for v in extra.values():
        v.setflags(write=False)
    settings = meta.pop("settings")
    meta.pop("events", None)
    return Recording(rows=rows, settings=settings, events=events, meta=meta, extra=extra, paths=paths)


def _read_rows(path: Path, own: list[tuple[str, int]], rows_said: int, finished: bool) -> np.ndarray:
    width = sum(w for _, w in own)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise RecordingError(f"no recording rows {str(path)!r}: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise RecordingError(f"{str(path)!r} is not a regular file")
        size = st.st_size
        n = size // (8 * width)
        if finished and size != rows_said * 8 * width:
            raise RecordingError(f"{str(path)!r} holds {size} bytes, but its sidecar says {rows_said} rows of "
                                 f"{width} float64 ({rows_said * 8 * width} bytes); the file is damaged")  # fmt: skip
        if n == 0:
            return np.empty((0, width))
        with os.fdopen(os.dup(fd), "rb") as fh:  # the map outlives the descriptor
            return np.memmap(fh, dtype=DTYPE, mode="r", shape=(n, width))
    finally:
        os.close(fd)


def _read_csv(path: Path, own: list[tuple[str, int]], rows_said: int, finished: bool) -> np.ndarray:
    # Version 1: a header line of the expanded field names, then one line of repr'd floats per row.
    own_header = [n if w == 1 else f"{n}_{i}" for n, w in own for i in range(w)]
    width = len(own_header)
    cap = len(",".join(own_header)) + 2 + rows_said * (width * CSV_BYTES_PER_VALUE + 1)
    try:
        text = read_regular_file(path, cap if finished else UNFINISHED_CSV_MAX_BYTES).decode("utf-8")
    except UnreadableFile as exc:
        raise RecordingError(str(exc)) from None
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{str(path)!r} is not UTF-8 text: {exc}") from None
    first, _, body = text.partition("\n")
    header = first.rstrip("\r").split(",")
    if header != own_header:
        bad = next((i for i, (a, b) in enumerate(zip(header, own_header)) if a != b),
                   min(len(header), width))  # fmt: skip
        got = header[bad] if bad < len(header) else "<end of line>"
        want = own_header[bad] if bad < width else "<end of line>"
        raise RecordingError(
            f"CSV header of {str(path)!r} does not match its sidecar's fields: column {bad} is {got!r}, "
            f"expected {want!r} ({len(header)} columns, expected {width})"
        )
    lines = body.split("\n")
    # The last element is "" after a final newline, or a partial line of an interrupted recording.
    if lines and (lines[-1] == "" or not finished):
        lines.pop()
    try:
        stored = np.loadtxt(lines, delimiter=",", ndmin=2) if lines else np.empty((0, width))
    except ValueError as exc:
        raise RecordingError(f"bad row in {str(path)!r}: {exc}") from exc
    if stored.shape[1] != width:
        raise RecordingError(f"rows of {str(path)!r} have {stored.shape[1]} values, expected {width}")
    if finished and stored.shape[0] != rows_said:
        raise RecordingError(
            f"{str(path)!r} holds {stored.shape[0]} rows but its sidecar says {rows_said}; the file is truncated"
        )
    return stored


def _events(meta: dict, paths: RecordingPaths, finished: bool) -> list:
    # Version 1: the finished sidecar holds the whole log. Version 2: the event lines, and once finished the
    # sidecar's count of them and the events that did not reach them.
    rest = meta.get("events", [])
    if (finished or meta.get("version") == 1) and not isinstance(meta.get("events"), list):
        raise RecordingError(f"sidecar {str(paths.sidecar)!r} lacks 'events' (a list)")
    if meta.get("version") == 1:
        return rest
    lines = _event_lines(paths) if paths.events.exists() else []
    if not finished:
        return lines
    in_file = meta.get("events_in_file")
    if not (type(in_file) is int and 0 <= in_file <= len(lines)):
        raise RecordingError(f"sidecar {str(paths.sidecar)!r} says {in_file!r} events are in "
                             f"{str(paths.events)!r}, which holds {len(lines)}")  # fmt: skip
    return lines[:in_file] + rest


def _event_lines(paths: RecordingPaths) -> list:
    try:
        raw = read_regular_file(paths.events, EVENTS_MAX_BYTES)
    except UnreadableFile as exc:
        raise RecordingError(str(exc)) from None
    out = []
    for line in raw.split(b"\n")[:-1]:  # the part after the last newline is a line cut short
        try:
            out.append(json.loads(line))
        except ValueError as exc:
            raise RecordingError(f"bad event line in {str(paths.events)!r}: {exc}") from None
    return out


def _own_layout(fields: Any, sidecar: Path) -> list[tuple[str, int]]:
    # The recording's own telemetry layout, as its sidecar states it: [[name, width], ...].
    ok = isinstance(fields, list) and len(fields) > 0
    out: list[tuple[str, int]] = []
    for item in fields if ok else ():
        if not (isinstance(item, list) and len(item) == 2 and isinstance(item[0], str) and type(item[1]) is int
                and item[1] >= 1 and _valid_field_name(item[0])):  # fmt: skip
            ok = False
            break
        out.append((item[0], item[1]))
    if not ok or len({n for n, _ in out}) != len(out):
        raise RecordingError(f"sidecar {str(sidecar)!r} has no valid 'fields' (a list of [name, width], names unique)")
    return out


def _valid_field_name(name: str) -> bool:
    return 0 < len(name) <= 64 and name[0].isascii() and name[0].isalpha() and set(name) <= _FIELD_NAME_CHARS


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
    extra = {n: np.array(stored[:, j : j + w].reshape(-1) if w == 1 else stored[:, j : j + w])
             for n, (j, w) in at.items() if known.get(n) != w}  # fmt: skip
    return rows, missing, extra
