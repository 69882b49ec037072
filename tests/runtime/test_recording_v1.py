"""Version 1 recordings (rows as CSV text, made before the binary rows) still load, with the same checks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from blocking import returns_within

from exoffc_core.records.export import export_recording
from exoffc_core.runtime.recording_file import HEADER, RecordingError, load_recording
from exoffc_core.runtime.telemetry import FIELDS, OFFSETS, ROW_WIDTH

EVENTS = [{"t": 0.0, "kind": "arm", "sender": "gui", "detail": "armed by the clinician"}]


def v1_recording(folder: Path, rows: np.ndarray, name: str = "old", finished: bool = True) -> Path:
    """A recording as version 1 wrote it: ``<name>.csv`` (header, then each row's floats as repr) and its sidecar."""
    csv = folder / f"{name}.csv"
    csv.write_text(",".join(HEADER) + "\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows.tolist()))
    meta = {
        "format": "exoffc-recording", "version": 1, "settings": {"rate_hz": 1000}, "fields": [list(f) for f in FIELDS],
        "rows": len(rows), "dropped_rows": 0, "dropped_events": 0, "events": EVENTS,
        "started_wall": "2026-12-01T10:00:00+00:00",
        "stopped_wall": "2026-12-01T10:01:00+00:00" if finished else None,
    }  # fmt: skip
    csv.with_suffix(".json").write_text(json.dumps(meta))
    return csv


def rows_of(n: int) -> np.ndarray:
    rng = np.random.default_rng(1)
    rows = rng.normal(size=(n, ROW_WIDTH)) * 10.0 ** rng.integers(-12, 12, size=(n, ROW_WIDTH))
    rows[:, OFFSETS["tick"]] = np.arange(n)[:, None]
    rows[1, OFFSETS["d"]] = np.inf
    rows[2, OFFSETS["a_true"]] = np.nan
    return rows


def test_a_version_1_recording_loads_bit_exact_by_its_csv_or_its_sidecar(tmp_path: Path) -> None:
    rows = rows_of(30)
    csv = v1_recording(tmp_path, rows)
    for target in (csv, csv.with_suffix(".json"), tmp_path):
        got = load_recording(target)
        np.testing.assert_array_equal(got.rows, rows)
        assert got.events == EVENTS and got.meta["version"] == 1 and got.finished


def test_the_csv_export_of_a_version_2_recording_is_version_1_s_table(tmp_path: Path) -> None:
    """The CSV export writes the table version 1 kept: same header, same text, row for row."""
    from exoffc_core.runtime.recording import Recorder

    rows = rows_of(25)
    with Recorder(tmp_path, "new", {"rate_hz": 1000}) as rec:
        for r in rows:
            rec.record(r)
    out = export_recording(tmp_path / "new.json", "csv")
    assert out == tmp_path / "new.csv"
    (tmp_path / "ref").mkdir()
    assert out.read_text() == v1_recording(tmp_path / "ref", rows).read_text()


def test_an_unfinished_version_1_recording_loads_its_complete_lines(tmp_path: Path) -> None:
    rows = rows_of(10)
    csv = v1_recording(tmp_path, rows, finished=False)
    with open(csv, "a") as fh:
        fh.write("0.5,1.0,2")  # a partial line cut by a crash
    np.testing.assert_array_equal(load_recording(csv).rows, rows)


@pytest.mark.parametrize(
    ("header", "message"),
    [
        (HEADER[:-1], rf"column {ROW_WIDTH - 1} is '<end of line>', expected '{HEADER[-1]}'"),
        (("t", "tick", "q1", *HEADER[3:]), r"column 2 is 'q1', expected 'q_0'"),
        ((*HEADER, "extra"), rf"column {ROW_WIDTH} is 'extra', expected '<end of line>'"),
    ],
)
def test_csv_header_mismatch_raises(tmp_path: Path, header: tuple[str, ...], message: str) -> None:
    csv = v1_recording(tmp_path, rows_of(20))
    lines = csv.read_text().split("\n")
    csv.write_text("\n".join([",".join(header), *lines[1:]]))
    with pytest.raises(RecordingError, match=f"does not match its sidecar's fields: {message}"):
        load_recording(csv)


def test_truncated_csv_of_a_finished_recording_raises(tmp_path: Path) -> None:
    csv = v1_recording(tmp_path, rows_of(20))
    lines = csv.read_text().split("\n")
    csv.write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(RecordingError, match="holds 18 rows but its sidecar says 20"):
        load_recording(csv)


def test_bad_number_in_a_row_raises(tmp_path: Path) -> None:
    csv = v1_recording(tmp_path, rows_of(20))
    lines = csv.read_text().split("\n")
    lines[2] = "oops," + lines[2].split(",", 1)[1]
    csv.write_text("\n".join(lines))
    with pytest.raises(RecordingError, match="bad row"):
        load_recording(csv)


def test_an_oversized_csv_is_refused_before_parsing(tmp_path: Path) -> None:
    """A finished recording's CSV can be no longer than its sidecar's row count allows."""
    csv = v1_recording(tmp_path, rows_of(20))
    csv.write_text(csv.read_text() + ("1," * 200 + "\n") * 200)
    with pytest.raises(RecordingError, match="larger than the .* bytes allowed"):
        returns_within(lambda: load_recording(csv))
