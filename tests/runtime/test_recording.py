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
from exoffc_core.runtime.recording import HEADER, Recorder, RecordingError, load_recording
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
    return rec.csv_path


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
    got = load_recording(tmp_path / "round_trip.csv")
    assert got.rows.shape == (3000, ROW_WIDTH)
    np.testing.assert_array_equal(got.rows, rows)  # bit-exact; NaN compare equal here
    assert np.array_equal(np.isnan(got.rows), np.isnan(rows))
    assert np.signbit(got.rows[5, OFFSETS["q"]]).all()
    assert got.events == [{"t": t, "kind": k, "sender": s, "detail": d} for t, k, s, d in events]
    assert got.settings == SETTINGS
    assert got.meta["rows"] == 3000 and got.meta["dropped_rows"] == 0
    assert got.meta["format"] == "exoffc-recording" and got.meta["version"] == 1
    assert got.meta["fields"] == [[n, w] for n, w in FIELDS]
    assert got.meta["started_wall"] <= got.meta["stopped_wall"]


def test_csv_header_expands_vector_fields(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path)
    header = csv_path.read_text().splitlines()[0].split(",")
    assert header == list(HEADER) and len(header) == ROW_WIDTH
    assert header[:6] == ["t", "tick", "q_0", "q_1", "qd_0", "qd_1"]
    assert "a_hat_7" in header and "a_hat_8" not in header and "d" in header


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
    assert not rec.csv_path.exists() and not rec.sidecar_path.exists()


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
    got = load_recording(rec.csv_path)
    np.testing.assert_array_equal(got.rows, rows[1:2])
    assert [e["kind"] for e in got.events] == ["inside"]
    assert rec.rows_written == 1 and rec.dropped_rows == 0


def test_record_after_stop_leaves_the_files_alone(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, "after", SETTINGS).start()
    rec.stop()
    before = (rec.csv_path.read_bytes(), rec.sidecar_path.read_bytes())
    for row in make_rows(100):
        rec.record(row)
    assert (rec.csv_path.read_bytes(), rec.sidecar_path.read_bytes()) == before


@pytest.mark.parametrize("buffer_rows", [60_000, 16, 1])
def test_record_never_blocks_and_drops_are_counted_exactly(tmp_path: Path, buffer_rows: int) -> None:
    n = 100_000
    row = np.zeros(ROW_WIDTH)
    rec = Recorder(tmp_path, f"burst{buffer_rows}", {}, buffer_rows=buffer_rows).start()
    for i in range(n):
        row[OFFSETS["tick"]] = i
        rec.record(row)
    rec.stop()
    got = load_recording(rec.csv_path)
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
    (event,) = load_recording(rec.csv_path).events
    assert event == {
        "t": 0.5,
        "kind": "SetGains",
        "sender": "gui",
        "detail": {"gains": [1.0, 2.0], "n": 3, "nested": {"a": [1, 2]}},
    }


def test_interrupted_recording_loads_its_complete_lines(tmp_path: Path) -> None:
    rows = make_rows(10)
    csv_path = recorded(tmp_path, rows=rows)
    meta = json.loads(csv_path.with_suffix(".json").read_text())
    meta["stopped_wall"] = None  # as left by the sidecar written at start()
    csv_path.with_suffix(".json").write_text(json.dumps(meta))
    with open(csv_path, "a") as fh:
        fh.write("0.5,1.0,2")  # a partial line cut by a crash
    got = load_recording(csv_path)
    np.testing.assert_array_equal(got.rows, rows)


def test_sidecar_is_present_while_recording(tmp_path: Path) -> None:
    with Recorder(tmp_path, "live", SETTINGS) as rec:
        meta = json.loads(rec.sidecar_path.read_text())
        assert meta["stopped_wall"] is None and meta["settings"] == SETTINGS
        load_recording(rec.csv_path)  # loadable while running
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


def test_existing_recording_is_not_overwritten(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path, name="taken")
    before = csv_path.read_bytes()
    with pytest.raises(RecordingError, match="already exists"):
        Recorder(tmp_path, "taken", {}).start()
    assert csv_path.read_bytes() == before


def test_start_after_stop_raises(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, "once", {}).start()
    rec.stop()
    with pytest.raises(RecordingError, match="already stopped"):
        rec.start()


def test_missing_csv_raises(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="no recording file"):
        load_recording(tmp_path / "absent.csv")


def test_missing_sidecar_raises(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path)
    csv_path.with_suffix(".json").unlink()
    with pytest.raises(RecordingError, match="sidecar .* is missing"):
        load_recording(csv_path)


def edit_sidecar(csv_path: Path, **change) -> None:
    sidecar = csv_path.with_suffix(".json")
    sidecar.write_text(json.dumps({**json.loads(sidecar.read_text()), **change}))


def test_malformed_sidecar_raises(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path)
    csv_path.with_suffix(".json").write_text('{"format": "exoffc-recording", "version": 1,')
    with pytest.raises(RecordingError, match="not valid JSON"):
        load_recording(csv_path)


def test_sidecar_of_another_format_raises(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path)
    edit_sidecar(csv_path, format="something-else")
    with pytest.raises(RecordingError, match="format 'something-else', expected 'exoffc-recording'"):
        load_recording(csv_path)


def test_sidecar_that_is_not_an_object_raises(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path)
    csv_path.with_suffix(".json").write_text("[1, 2]")
    with pytest.raises(RecordingError, match="expected 'exoffc-recording'"):
        load_recording(csv_path)


def test_wrong_version_raises(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path)
    edit_sidecar(csv_path, version=2)
    with pytest.raises(RecordingError, match="version 2; this exoffc reads version 1"):
        load_recording(csv_path)


def test_a_recording_of_another_telemetry_layout_loads_by_its_own_fields(tmp_path: Path) -> None:
    """A recording made before a telemetry change: fields in another order, one this version has that it lacks
    (NaN), one it has that this version does not know (kept apart), one at another width (both)."""
    rows = make_rows(20, seed=3)
    csv_path = recorded(tmp_path, rows=rows)
    current = [[n, w] for n, w in FIELDS]
    old = [f for f in current if f[0] not in ("compensation", "q")]  # an older version without these two
    old = old[::-1] + [["legacy_gain", 1], ["q", 3]]  # reordered, an unknown field, q at another width
    legacy = np.linspace(0.0, 1.0, 20)
    q3 = np.column_stack([rows[:, OFFSETS["q"]], np.arange(20.0)])
    parts = {n: rows[:, OFFSETS[n]].reshape(20, w) for n, w in FIELDS}
    stored = np.hstack([parts[n] for n, _ in old[:-2]] + [legacy[:, None], q3])
    header = [n if w == 1 else f"{n}_{i}" for n, w in old for i in range(w)]
    csv_path.write_text(",".join(header) + "\n" + "\n".join(",".join(repr(float(x)) for x in r) for r in stored)
                        + "\n")  # fmt: skip
    edit_sidecar(csv_path, fields=old)
    rec = load_recording(csv_path)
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
    csv_path = recorded(tmp_path)
    edit_sidecar(csv_path, fields=fields)
    with pytest.raises(RecordingError, match="no valid 'fields'"):
        load_recording(csv_path)


def test_sidecar_fields_that_do_not_match_the_csv_raise(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path)
    edit_sidecar(csv_path, fields=[[n, w] for n, w in FIELDS][:-1])
    with pytest.raises(RecordingError, match="does not match its sidecar's fields"):
        load_recording(csv_path)


def test_sidecar_without_events_raises(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path)
    meta = json.loads(csv_path.with_suffix(".json").read_text())
    del meta["events"]
    csv_path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(RecordingError, match="lacks 'events'"):
        load_recording(csv_path)


@pytest.mark.parametrize(
    ("header", "message"),
    [
        (HEADER[:-1], rf"column {ROW_WIDTH - 1} is '<end of line>', expected '{HEADER[-1]}'"),
        (("t", "tick", "q1", *HEADER[3:]), r"column 2 is 'q1', expected 'q_0'"),
        ((*HEADER, "extra"), rf"column {ROW_WIDTH} is 'extra', expected '<end of line>'"),
    ],
)
def test_csv_header_mismatch_raises(tmp_path: Path, header: tuple[str, ...], message: str) -> None:
    csv_path = recorded(tmp_path)
    lines = csv_path.read_text().split("\n")
    csv_path.write_text("\n".join([",".join(header), *lines[1:]]))
    with pytest.raises(RecordingError, match=f"does not match its sidecar's fields: {message}"):
        load_recording(csv_path)


def test_truncated_csv_of_a_finished_recording_raises(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path)
    lines = csv_path.read_text().split("\n")
    csv_path.write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(RecordingError, match="holds 18 rows but its sidecar says 20"):
        load_recording(csv_path)


def test_bad_number_in_a_row_raises(tmp_path: Path) -> None:
    csv_path = recorded(tmp_path)
    lines = csv_path.read_text().split("\n")
    lines[2] = "oops," + lines[2].split(",", 1)[1]
    csv_path.write_text("\n".join(lines))
    with pytest.raises(RecordingError, match="bad row"):
        load_recording(csv_path)


# -- files that are not what they claim (issue 17: every file read from a user's directory) ---------------------
def _fifo_instead(path: Path) -> None:
    path.unlink()
    os.mkfifo(path)


@pytest.mark.parametrize("damage, says", [
    (lambda csv: _fifo_instead(csv.with_suffix(".json")), r"session\.json: not a regular file \(a FIFO\)"),
    (lambda csv: _fifo_instead(csv), r"session\.csv: not a regular file \(a FIFO\)"),
    (lambda csv: csv.with_suffix(".json").write_text(
        csv.with_suffix(".json").read_text().replace("{", '{"rows": 0, ', 1)), "the key 'rows' appears twice"),
    (lambda csv: csv.with_suffix(".json").write_text('{"format": ' + "[" * 100 + "]" * 100 + "}"),
     "nested 101 levels deep"),
    (lambda csv: csv.write_text(csv.read_text() + ("1," * 200 + "\n") * 200), "larger than the .* bytes allowed"),
])  # fmt: skip
def test_a_fifo_a_key_twice_deep_nesting_or_an_oversized_csv_is_refused_at_once_naming_the_file(
    tmp_path: Path, damage, says: str
) -> None:
    """Each read at once (a FIFO would block a plain open for ever), capped before parsing (a finished recording's
    CSV can be no longer than its sidecar's row count allows), JSON bounded in depth with no key twice."""
    csv_path = recorded(tmp_path)
    damage(csv_path)
    try:
        with pytest.raises(RecordingError, match=says):
            returns_within(lambda: load_recording(csv_path))
    finally:
        for p in (csv_path, csv_path.with_suffix(".json")):  # a reader still blocked (a failing test) returns
            if p.exists() and not p.is_file():
                with contextlib.suppress(OSError):
                    os.close(os.open(p, os.O_WRONLY | os.O_NONBLOCK))
