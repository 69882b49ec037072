"""Recording: round trip through real files, a loop thread that never blocks, clear errors on foreign files."""

from __future__ import annotations

import contextlib
import json
import os
import threading
from pathlib import Path

import numpy as np
import pytest
from blocking import returns_within

from exoffc_core.errors import ExoffcError
from exoffc_core.runtime.recording import Recorder
from exoffc_core.runtime.recording_file import ROW_BYTES, RecordingError, load_recording
from exoffc_core.runtime.telemetry import FIELDS, OFFSETS, ROW_WIDTH, column

SETTINGS = {"rate_hz": 1000, "gains": {"tunnel_half_width": 0.02, "K_ft": 5.0}, "patient": "passive", "list": [1, 2]}


def make_rows(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = rng.normal(size=(n, ROW_WIDTH)) * 10.0 ** rng.integers(-12, 12, size=(n, ROW_WIDTH))
    rows[:, OFFSETS["tick"]] = np.arange(n)[:, None]
    rows[:, OFFSETS["t"]] = np.arange(n)[:, None] * 1e-3
    rows[::7, OFFSETS["a_true"]] = np.nan
    if n > 5:
        rows[3, OFFSETS["d"]] = np.inf
        rows[4, OFFSETS["d"]] = -np.inf
        rows[5, OFFSETS["q"]] = -0.0
    return rows


def recorded(tmp_path: Path, name: str = "session", rows: np.ndarray | None = None, **kwargs) -> Path:
    """A finished recording of ``rows`` (default: 20 rows) with two events."""
    rows = make_rows(20) if rows is None else rows
    with Recorder(tmp_path, name, SETTINGS, **kwargs) as rec:
        for row in rows:
            rec.record(row)
        rec.event(0.0, "arm", "gui", "armed by the clinician")
        rec.event(0.01, "SetGains", "gui:client-3", {"accepted": True, "reason": ""})
    return rec.sidecar_path


def test_round_trip_with_a_loop_thread_and_an_event_thread(tmp_path: Path) -> None:
    rows = make_rows(3000)
    events = [(i * 0.5e-3, f"kind{i % 3}", f"sender{i % 2}", {"i": i, "x": [1.5, None, "a"]} if i % 2 else f"text {i}")
              for i in range(300)]  # fmt: skip
    rec = Recorder(tmp_path, "round_trip", SETTINGS)
    rec.start()
    go = threading.Barrier(2)

    def loop() -> None:
        go.wait()
        buf = np.empty(ROW_WIDTH)  # one reused buffer, as the loop does
        for row in rows:
            buf[:] = row
            rec.record(buf)

    def gui() -> None:
        go.wait()
        for e in events:
            rec.event(*e)

    threads = [threading.Thread(target=loop), threading.Thread(target=gui)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    rec.stop()
    got = load_recording(tmp_path / "round_trip.json")
    assert got.rows.shape == (3000, ROW_WIDTH)
    np.testing.assert_array_equal(got.rows, rows)  # bit-exact; NaN compare equal here
    assert np.array_equal(np.isnan(got.rows), np.isnan(rows))
    assert np.signbit(got.rows[5, OFFSETS["q"]]).all()
    assert got.events == [{"t": t, "kind": k, "sender": s, "detail": d} for t, k, s, d in events]
    assert got.settings == SETTINGS
    assert got.meta["rows"] == 3000 and got.meta["dropped_rows"] == 0
    assert got.meta["format"] == "exoffc-recording" and got.meta["version"] == 2
    assert got.meta["fields"] == [[n, w] for n, w in FIELDS]
    assert got.meta["started_wall"] <= got.meta["stopped_wall"]


def test_the_rows_file_is_the_rows_as_little_endian_float64(tmp_path: Path) -> None:
    rows = make_rows(20)
    sidecar = recorded(tmp_path, rows=rows)
    raw = sidecar.with_suffix(".rows").read_bytes()
    assert len(raw) == 20 * ROW_BYTES == 20 * ROW_WIDTH * 8
    assert np.frombuffer(raw, dtype="<f8").reshape(20, ROW_WIDTH).tobytes() == rows.astype("<f8").tobytes()
    meta = json.loads(sidecar.read_text())
    assert meta["dtype"] == "<f8" and meta["row_width"] == ROW_WIDTH and meta["stop_reason"] == ""
    lines = sidecar.with_suffix(".events.jsonl").read_text().splitlines()
    assert meta["events_in_file"] == 2 and meta["events"] == []  # the whole log reached its file, as it happened
    assert [json.loads(x) for x in lines] == load_recording(sidecar).events


def test_a_finished_recording_streams_from_disk(tmp_path: Path) -> None:
    got = load_recording(recorded(tmp_path, rows=make_rows(50)))
    assert isinstance(got.rows, np.memmap) and got.finished
    assert load_recording(tmp_path).rows.shape == (50, ROW_WIDTH)  # the folder of one recording names it
    assert load_recording(tmp_path / "session.rows").events == got.events


def test_column_of_a_recording(tmp_path: Path) -> None:
    rows = make_rows(20)
    got = load_recording(recorded(tmp_path, rows=rows))
    np.testing.assert_array_equal(got.column("q"), rows[:, OFFSETS["q"]])
    np.testing.assert_array_equal(got.column("tick"), np.arange(20))
    with pytest.raises(RecordingError, match="no telemetry field 'qq'"):
        got.column("qq")


def test_loaded_rows_are_read_only(tmp_path: Path) -> None:
    got = load_recording(recorded(tmp_path))
    with pytest.raises(ValueError):
        got.rows[0, 0] = 1.0


def test_stop_is_idempotent(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, "twice", SETTINGS).start()
    rec.record(make_rows(1)[0])
    rec.stop()
    sidecar = rec.sidecar_path.read_text()
    rec.stop()
    assert rec.sidecar_path.read_text() == sidecar
    assert not rec.running


def test_stop_before_start_does_nothing(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, "never", SETTINGS)
    rec.stop()
    assert not rec.rows_path.exists() and not rec.sidecar_path.exists()


def test_record_and_event_outside_start_stop_are_ignored(tmp_path: Path) -> None:
    rows = make_rows(5)
    rec = Recorder(tmp_path, "window", SETTINGS)
    rec.record(rows[0])
    rec.event(0.0, "early", "test", "")
    rec.start()
    rec.record(rows[1])
    rec.event(1.0, "inside", "test", "")
    rec.stop()
    rec.record(rows[2])
    rec.event(2.0, "late", "test", "")
    got = load_recording(rec.sidecar_path)
    np.testing.assert_array_equal(got.rows, rows[1:2])
    assert [e["kind"] for e in got.events] == ["inside"]
    assert rec.rows_written == 1 and rec.dropped_rows == 0


def test_record_after_stop_leaves_the_files_alone(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, "after", SETTINGS).start()
    rec.stop()
    before = (rec.rows_path.read_bytes(), rec.sidecar_path.read_bytes())
    for row in make_rows(100):
        rec.record(row)
    assert (rec.rows_path.read_bytes(), rec.sidecar_path.read_bytes()) == before


@pytest.mark.parametrize("buffer_rows", [60_000, 16, 1])
def test_record_never_blocks_and_drops_are_counted_exactly(tmp_path: Path, buffer_rows: int) -> None:
    n = 100_000
    row = np.zeros(ROW_WIDTH)
    rec = Recorder(tmp_path, f"burst{buffer_rows}", {}, buffer_rows=buffer_rows).start()
    for i in range(n):
        row[OFFSETS["tick"]] = i
        rec.record(row)
    rec.stop()
    got = load_recording(rec.sidecar_path)
    ticks = got.column("tick")
    assert len(ticks) + got.meta["dropped_rows"] == n
    assert rec.rows_written == len(ticks) and rec.dropped_rows == got.meta["dropped_rows"]
    assert np.all(np.diff(ticks) > 0) and set(ticks) <= set(range(n))  # order kept, nothing invented


def test_a_row_of_the_wrong_width_is_dropped_not_raised(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, "width", {}).start()
    rec.record(np.zeros(ROW_WIDTH + 1))
    rec.record(np.zeros(ROW_WIDTH))
    rec.stop()
    assert rec.rows_written == 1 and rec.dropped_rows == 1


def test_empty_recording_loads(tmp_path: Path) -> None:
    got = load_recording(recorded(tmp_path, rows=np.empty((0, ROW_WIDTH))))
    assert got.rows.shape == (0, ROW_WIDTH)
    assert len(got.events) == 2


def test_event_detail_is_copied_and_made_json(tmp_path: Path) -> None:
    detail = {"gains": np.array([1.0, 2.0]), "n": np.int64(3), "nested": {"a": (1, 2)}}
    rec = Recorder(tmp_path, "detail", {}).start()
    rec.event(0.5, "SetGains", "gui", detail)
    detail["nested"]["a"] = "changed"
    rec.stop()
    (event,) = load_recording(rec.sidecar_path).events
    assert event == {
        "t": 0.5,
        "kind": "SetGains",
        "sender": "gui",
        "detail": {"gains": [1.0, 2.0], "n": 3, "nested": {"a": [1, 2]}},
    }


def test_a_recording_cut_short_loads_its_whole_rows_and_complete_event_lines(tmp_path: Path) -> None:
    """As a crash leaves it: the first sidecar (no stop time, no events), a row and an event line cut short."""
    rows = make_rows(10)
    sidecar = recorded(tmp_path, rows=rows)
    meta = json.loads(sidecar.read_text())
    meta["stopped_wall"] = None  # as written at start()
    del meta["events"]
    sidecar.write_text(json.dumps(meta))
    with open(sidecar.with_suffix(".rows"), "ab") as fh:
        fh.write(b"\x00" * (ROW_BYTES // 2))
    with open(sidecar.with_suffix(".events.jsonl"), "a") as fh:
        fh.write('{"t": 0.5, "kind": "cut')
    got = load_recording(sidecar)
    assert not got.finished
    np.testing.assert_array_equal(got.rows, rows)
    assert [e["kind"] for e in got.events] == ["arm", "SetGains"]


def test_a_finished_recording_whose_rows_are_not_all_there_is_refused(tmp_path: Path) -> None:
    sidecar = recorded(tmp_path)
    path = sidecar.with_suffix(".rows")
    path.write_bytes(path.read_bytes()[: -ROW_BYTES - 3])
    with pytest.raises(RecordingError, match="its sidecar says 20 rows .* the file is damaged"):
        load_recording(sidecar)


def test_sidecar_is_present_while_recording(tmp_path: Path) -> None:
    with Recorder(tmp_path, "live", SETTINGS) as rec:
        meta = json.loads(rec.sidecar_path.read_text())
        assert meta["stopped_wall"] is None and meta["settings"] == SETTINGS
        assert not load_recording(rec.sidecar_path).finished  # loadable while running
    assert json.loads(rec.sidecar_path.read_text())["stopped_wall"] is not None


# -- errors --------------------------------------------------------------------------------------
def test_recording_error_is_an_exoffc_error() -> None:
    assert issubclass(RecordingError, ExoffcError)


@pytest.mark.parametrize("name", ["", "a/b", "../x", "a b", "x" * 65, "é"])
def test_bad_name_raises(tmp_path: Path, name: str) -> None:
    with pytest.raises(RecordingError, match="recording name must match"):
        Recorder(tmp_path, name, {})


def test_missing_directory_raises(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="does not exist"):
        Recorder(tmp_path / "nope", "x", {})


def test_settings_not_json_raises(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="JSON-serializable"):
        Recorder(tmp_path, "x", {"gains": object()})


@pytest.mark.parametrize("suffix", [".json", ".rows", ".events.jsonl", ".csv"])
def test_existing_recording_is_not_overwritten(tmp_path: Path, suffix: str) -> None:
    """Any file of the name, a version 1 recording's CSV too, keeps the name taken; nothing is touched."""
    (tmp_path / f"taken{suffix}").write_bytes(b"before")
    with pytest.raises(RecordingError, match="already exists"):
        Recorder(tmp_path, "taken", {}).start()
    assert [p.name for p in tmp_path.iterdir()] == [f"taken{suffix}"]
    assert (tmp_path / f"taken{suffix}").read_bytes() == b"before"


def test_start_after_stop_raises(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, "once", {}).start()
    rec.stop()
    with pytest.raises(RecordingError, match="already stopped"):
        rec.start()


def test_missing_rows_raise(tmp_path: Path) -> None:
    sidecar = recorded(tmp_path)
    sidecar.with_suffix(".rows").unlink()
    with pytest.raises(RecordingError, match="no recording rows"):
        load_recording(sidecar)


def test_a_folder_without_exactly_one_recording_is_refused(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="exactly one recording .* found none"):
        load_recording(tmp_path)
    recorded(tmp_path, name="a")
    recorded(tmp_path, name="b")
    with pytest.raises(RecordingError, match="found a.json, b.json"):
        load_recording(tmp_path)
    with pytest.raises(RecordingError, match="not a recording's file"):
        load_recording(tmp_path / "a.txt")


def test_missing_sidecar_raises(tmp_path: Path) -> None:
    sidecar = recorded(tmp_path)
    sidecar.unlink()
    with pytest.raises(RecordingError, match="sidecar .* is missing"):
        load_recording(sidecar.with_suffix(".rows"))


def edit_sidecar(sidecar: Path, **change) -> None:
    sidecar.write_text(json.dumps({**json.loads(sidecar.read_text()), **change}))


def test_malformed_sidecar_raises(tmp_path: Path) -> None:
    sidecar = recorded(tmp_path)
    sidecar.write_text('{"format": "exoffc-recording", "version": 1,')
    with pytest.raises(RecordingError, match="not valid JSON"):
        load_recording(sidecar)


def test_sidecar_of_another_format_raises(tmp_path: Path) -> None:
    sidecar = recorded(tmp_path)
    edit_sidecar(sidecar, format="something-else")
    with pytest.raises(RecordingError, match="format 'something-else', expected 'exoffc-recording'"):
        load_recording(sidecar)


def test_sidecar_that_is_not_an_object_raises(tmp_path: Path) -> None:
    sidecar = recorded(tmp_path)
    sidecar.write_text("[1, 2]")
    with pytest.raises(RecordingError, match="expected 'exoffc-recording'"):
        load_recording(sidecar)


def test_wrong_version_raises(tmp_path: Path) -> None:
    sidecar = recorded(tmp_path)
    edit_sidecar(sidecar, version=3)
    with pytest.raises(RecordingError, match="version 3; this exoffc reads versions 1, 2"):
        load_recording(sidecar)


def test_a_recording_of_another_telemetry_layout_loads_by_its_own_fields(tmp_path: Path) -> None:
    """A recording made before a telemetry change: fields in another order, one this version has that it lacks
    (NaN), one it has that this version does not know (kept apart), one at another width (both)."""
    rows = make_rows(20, seed=3)
    sidecar = recorded(tmp_path, rows=rows)
    current = [[n, w] for n, w in FIELDS]
    old = [f for f in current if f[0] not in ("compensation", "q")]  # an older version without these two
    old = old[::-1] + [["legacy_gain", 1], ["q", 3]]  # reordered, an unknown field, q at another width
    legacy = np.linspace(0.0, 1.0, 20)
    q3 = np.column_stack([rows[:, OFFSETS["q"]], np.arange(20.0)])
    parts = {n: rows[:, OFFSETS[n]].reshape(20, w) for n, w in FIELDS}
    stored = np.hstack([parts[n] for n, _ in old[:-2]] + [legacy[:, None], q3])
    sidecar.with_suffix(".rows").write_bytes(stored.astype("<f8").tobytes())
    edit_sidecar(sidecar, fields=old)
    rec = load_recording(sidecar)
    assert rec.meta["missing_fields"] == ["q", "compensation"] and rec.meta["extra_fields"] == ["legacy_gain", "q"]
    assert np.all(np.isnan(rec.column("q"))) and np.all(np.isnan(rec.column("compensation")))
    for name, _ in FIELDS:
        if name not in ("q", "compensation"):
            np.testing.assert_array_equal(rec.column(name), column(rows, name), err_msg=name)
    np.testing.assert_array_equal(rec.extra["legacy_gain"], legacy)
    np.testing.assert_array_equal(rec.extra["q"], q3)
    assert not rec.extra["q"].flags.writeable and not rec.rows.flags.writeable


@pytest.mark.parametrize("fields", [[], "q", [["q", 0]], [["q", 2], ["q", 2]], [["1q", 2]], [["q", 2.0]],
                                    [["q", True]]])  # fmt: skip
def test_sidecar_fields_that_are_not_a_layout_raise(tmp_path: Path, fields) -> None:
    sidecar = recorded(tmp_path)
    edit_sidecar(sidecar, fields=fields)
    with pytest.raises(RecordingError, match="no valid 'fields'"):
        load_recording(sidecar)


def test_sidecar_fields_that_do_not_match_the_rows_raise(tmp_path: Path) -> None:
    sidecar = recorded(tmp_path)
    edit_sidecar(sidecar, fields=[[n, w] for n, w in FIELDS][:-1])
    with pytest.raises(RecordingError, match="says 20 rows of 57 float64"):
        load_recording(sidecar)


def test_sidecar_without_events_raises(tmp_path: Path) -> None:
    sidecar = recorded(tmp_path)
    meta = json.loads(sidecar.read_text())
    del meta["events"]
    sidecar.write_text(json.dumps(meta))
    with pytest.raises(RecordingError, match="lacks 'events'"):
        load_recording(sidecar)


# -- files that are not what they claim (issue 17: every file read from a user's directory) ---------------------
def _fifo_instead(path: Path) -> None:
    path.unlink()
    os.mkfifo(path)


@pytest.mark.parametrize("damage, says", [
    (lambda sidecar: _fifo_instead(sidecar), r"session\.json: not a regular file \(a FIFO\)"),
    (lambda sidecar: _fifo_instead(sidecar.with_suffix(".rows")), r"session\.rows.* is not a regular file"),
    (lambda sidecar: sidecar.write_text(sidecar.read_text().replace("{", '{"rows": 0, ', 1)),
     "the key 'rows' appears twice"),
    (lambda sidecar: sidecar.write_text('{"format": ' + "[" * 100 + "]" * 100 + "}"), "nested 101 levels deep"),
])  # fmt: skip
def test_a_fifo_a_key_twice_or_deep_nesting_is_refused_at_once_naming_the_file(
    tmp_path: Path, damage, says: str
) -> None:
    """Each read at once (a FIFO would block a plain open for ever), JSON bounded in depth with no key twice."""
    sidecar = recorded(tmp_path)
    damage(sidecar)
    try:
        with pytest.raises(RecordingError, match=says):
            returns_within(lambda: load_recording(sidecar))
    finally:
        for p in (sidecar.with_suffix(".rows"), sidecar):  # a reader still blocked (a failing test) returns
            if p.exists() and not p.is_file():
                with contextlib.suppress(OSError):
                    os.close(os.open(p, os.O_WRONLY | os.O_NONBLOCK))
