"""Exports the gait lab opens (issue 18, item 5): a recorded simulated session as C3D and OpenSim ``.mot``.

The session: the ``natural`` set on the whole step, the simulated Table 1 leg, 20 s on a fake clock, recorded to real
files. The C3D file is read back by ezc3d (which wrote it) and by the independent pure-Python ``c3d`` package; the
``.mot`` by a reader written here from OpenSim's documented Storage format.
"""

from __future__ import annotations

import json
from pathlib import Path

import c3d as pyc3d
import ezc3d
import numpy as np
import pytest
from finished_recording import stop_and_load

from exoffc_core.cli.main import main as cli
from exoffc_core.control.gains import FieldGains
from exoffc_core.model.gait_data import FOOT_OFF
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.records import export as export_module
from exoffc_core.records.export import export_recording
from exoffc_core.records.gait_events import FOOT_OFF_LABEL, FOOT_STRIKE, foot_events
from exoffc_core.records.session_data import ExportError
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.recording_file import load_recording

SECONDS = 20.0


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """The recorded session's folder, the recording and the loop's completed cycles."""
    folder = tmp_path_factory.mktemp("session")
    cfg = LoopConfig(gains=FieldGains.natural(), path=PathChoice(reference="whole_step"), history_seconds=2.0)
    loop = build_loop(cfg, clock=FakeClock())
    loop.submit(C.StartRecording(str(folder), "session"))
    loop.run_for(SECONDS)
    recording = stop_and_load(loop, folder)
    return folder, recording, loop.completed_cycles


@pytest.fixture(scope="module")
def c3d_file(session):
    folder, _, _ = session
    return export_recording(folder, "c3d")


def test_the_c3d_file_holds_the_recorded_samples_rates_and_units(session, c3d_file):
    _, rec, _ = session
    c = ezc3d.c3d(str(c3d_file))
    assert c["parameters"]["POINT"]["RATE"]["value"][0] == 100.0
    assert c["parameters"]["ANALOG"]["RATE"]["value"][0] == 1000.0
    assert c["parameters"]["POINT"]["UNITS"]["value"] == ["mm"]
    assert c["parameters"]["POINT"]["LABELS"]["value"] == ["RHIP", "RKNEE", "RFOOT", "RFOOT_REF"]
    labels = c["parameters"]["ANALOG"]["LABELS"]["value"]
    units = dict(zip(labels, c["parameters"]["ANALOG"]["UNITS"]["value"]))
    assert units == {
        "RHipFlexion": "deg", "RKneeFlexion": "deg", "RHipFlexionMoment": "N.m", "RKneeFlexionMoment": "N.m",
        "RFieldForceX": "N", "RFieldForceZ": "N", "RDeviation": "mm",
    }  # fmt: skip
    points, analogs = c["data"]["points"], c["data"]["analogs"][0]
    frames = points.shape[2]
    assert frames == len(rec.rows) // 10 and analogs.shape[1] == 10 * frames
    # Every 10th sample, in mm, x forward and y up as C3D's X and Z (C3D stores float32).
    foot = rec.column("foot")[: 10 * frames : 10]
    np.testing.assert_allclose(points[0, 2], 1e3 * foot[:, 0], rtol=0, atol=1e-3)
    np.testing.assert_allclose(points[2, 2], 1e3 * foot[:, 1], rtol=0, atol=1e-3)
    assert np.all(points[1] == 0.0)
    # The knee at the thigh's length from the hip, the foot at the shank's from the knee.
    thigh = np.linalg.norm(points[:3, 1] - points[:3, 0], axis=0)
    shank = np.linalg.norm(points[:3, 2] - points[:3, 1], axis=0)
    np.testing.assert_allclose(thigh, 494.0, atol=1e-3)
    np.testing.assert_allclose(shank, 405.0, atol=1e-3)
    q = rec.column("q")[: 10 * frames]
    tau = rec.column("tau")[: 10 * frames]
    np.testing.assert_allclose(analogs[labels.index("RHipFlexion")], 180.0 - np.degrees(q[:, 0]), atol=1e-4)
    np.testing.assert_allclose(analogs[labels.index("RKneeFlexion")], np.degrees(q[:, 1]), atol=1e-4)
    np.testing.assert_allclose(analogs[labels.index("RHipFlexionMoment")], -tau[:, 0], atol=1e-4)
    np.testing.assert_allclose(analogs[labels.index("RKneeFlexionMoment")], tau[:, 1], atol=1e-4)
    np.testing.assert_allclose(analogs[labels.index("RDeviation")], 1e3 * rec.column("d")[: 10 * frames], atol=1e-4)


def test_the_c3d_events_are_the_foot_strikes_and_foot_offs_on_the_path(session, c3d_file):
    """Foot strike where the phase of P_d wraps to heel strike, foot off where it passes Free's normative 59 %,
    alternating, context Right, times from the first frame: one stride between strikes, as long as the loop's gait
    cycles, and stance (strike to foot off) the share natural timing gives it (60 %, within 3 points of 59 %)."""
    _, rec, cycles = session
    ev = ezc3d.c3d(str(c3d_file))["parameters"]["EVENT"]
    labels, contexts = ev["LABELS"]["value"], ev["CONTEXTS"]["value"]
    times = ev["TIMES"]["value"][0] * 60.0 + ev["TIMES"]["value"][1]
    assert set(contexts) == {"Right"} and ev["USED"]["value"][0] == len(labels)
    assert all(a != b for a, b in zip(labels, labels[1:])), labels
    t = rec.column("t") - rec.column("t")[0]
    phase = rec.column("gait_phase")
    for when, label in zip(times, labels):
        k = int(np.argmin(np.abs(t - when)))
        assert (phase[k] < 0.01) if label == FOOT_STRIKE else (FOOT_OFF["Free"] <= phase[k] < FOOT_OFF["Free"] + 0.01)
    strikes = times[np.array(labels) == FOOT_STRIKE]
    assert len(strikes) >= 5
    strides = np.diff(strikes)
    durations = np.array([c.duration for c in cycles[1:]])
    np.testing.assert_allclose(np.sort(strides)[[0, -1]], np.sort(durations)[[0, -1]], atol=0.01)
    for start, stride in zip(strikes, strides):
        off = times[(np.array(labels) == FOOT_OFF_LABEL) & (times > start) & (times < start + stride)]
        assert len(off) == 1 and abs((off[0] - start) / stride - FOOT_OFF["Free"]) <= 0.03, (start, off)


def test_the_independent_c3d_reader_reads_the_same_file(c3d_file):
    c = ezc3d.c3d(str(c3d_file))
    with open(c3d_file, "rb") as fh:
        reader = pyc3d.Reader(fh)
        assert reader.point_rate == 100.0 and reader.analog_rate == 1000.0
        assert [s.strip() for s in reader.point_labels] == c["parameters"]["POINT"]["LABELS"]["value"]
        assert [s.strip() for s in reader.analog_labels] == c["parameters"]["ANALOG"]["LABELS"]["value"]
        event = reader.get("EVENT")
        assert [s.strip() for s in event.get("LABELS").string_array] == c["parameters"]["EVENT"]["LABELS"]["value"]
        np.testing.assert_array_equal(event.get("TIMES").float_array, c["parameters"]["EVENT"]["TIMES"]["value"].T)
        assert reader.get("POINT").get("UNITS").string_array[0].strip() == "mm"
        frames = list(reader.read_frames())
    points = np.stack([p[:, :3] for _, p, _ in frames], axis=-1)  # (points, xyz, frames)
    analogs = np.concatenate([a for _, _, a in frames], axis=1)
    np.testing.assert_array_equal(points, np.transpose(c["data"]["points"][:3], (1, 0, 2)))
    np.testing.assert_allclose(analogs, c["data"]["analogs"][0], rtol=0, atol=0)


def read_mot(path: Path) -> tuple[str, dict[str, str], list[str], np.ndarray]:
    """OpenSim's Storage (.mot/.sto) format: the name on the first line, ``key=value`` lines, ``endheader``, the
    column labels (tab-separated, ``time`` first), then rows of numbers."""
    lines = path.read_text().splitlines()
    name, header = lines[0], {}
    k = 1
    while lines[k] != "endheader":
        key, sep, value = lines[k].partition("=")
        assert sep, f"header line {lines[k]!r} is not key=value"
        header[key] = value
        k += 1
    columns = lines[k + 1].split("\t")
    table = np.array([[float(x) for x in line.split("\t")] for line in lines[k + 2 :]])
    return name, header, columns, table


@pytest.mark.parametrize("side", ["right", "left"])
def test_the_mot_file_has_opensim_s_header_names_and_signs(session, side, tmp_path):
    folder, rec, _ = session
    out = export_recording(folder, "mot", tmp_path / f"{side}.mot", side)
    name, header, columns, table = read_mot(out)
    s = side[0]
    assert name == f"{side}.mot"
    assert header["version"] == "1" and header["inDegrees"] == "yes"
    assert int(header["nRows"]) == len(rec.rows) == len(table) and int(header["nColumns"]) == len(columns) == 4
    assert columns == ["time", "pelvis_tilt", f"hip_flexion_{s}", f"knee_angle_{s}"]
    np.testing.assert_allclose(table[:, 0], rec.column("t") - rec.column("t")[0], atol=1e-8)
    np.testing.assert_array_equal(table[:, 1], 0.0)
    q_deg = np.degrees(rec.column("q"))
    np.testing.assert_allclose(table[:, 2], 180.0 - q_deg[:, 0], atol=1e-6)
    np.testing.assert_allclose(table[:, 3], -q_deg[:, 1], atol=1e-6)
    assert np.all(table[:, 3] < 0.0), "gait2392's knee_angle is negative in flexion, and this knee is always flexed"


def test_a_left_leg_is_named_and_its_events_say_left(session, tmp_path):
    folder, _, _ = session
    c = ezc3d.c3d(str(export_recording(folder, "c3d", tmp_path / "left.c3d", "left")))
    assert c["parameters"]["POINT"]["LABELS"]["value"][0] == "LHIP"
    assert set(c["parameters"]["EVENT"]["CONTEXTS"]["value"]) == {"Left"}


def test_the_side_comes_from_the_recording_s_preset_unless_given(session, tmp_path):
    """A dashboard recording keeps its preset's leg_side: a left leg's export is named left without --side."""
    folder, _, _ = session
    copy = tmp_path / "left-leg"
    copy.mkdir()
    for suffix in (".rows", ".json", ".events.jsonl"):
        (copy / f"session{suffix}").write_bytes((folder / f"session{suffix}").read_bytes())
    meta = json.loads((copy / "session.json").read_text())
    meta["settings"]["preset"] = {"name": "p-007", "patient_id": "P007", "leg_side": "left"}
    (copy / "session.json").write_text(json.dumps(meta))
    c = ezc3d.c3d(str(export_recording(copy, "c3d")))
    assert c["parameters"]["POINT"]["LABELS"]["value"][0] == "LHIP"
    header = export_recording(copy, "mot").read_text().split("endheader")[1].split("\n")[1].split("\t")
    assert "knee_angle_l" in header and "knee_angle_r" not in header
    c = ezc3d.c3d(str(export_recording(copy, "c3d", tmp_path / "right.c3d", "right")))  # given: it holds
    assert c["parameters"]["POINT"]["LABELS"]["value"][0] == "RHIP"


def test_the_csv_export_is_the_recording_s_own_table(session, tmp_path):
    """Every row, every field (vectors expanded), read back bit-exact from the text."""
    folder, _, _ = session
    out = export_recording(folder, "csv", tmp_path / "copy.csv")
    rec = load_recording(folder)
    header = out.read_text().split("\n", 1)[0].split(",")
    assert header[:4] == ["t", "tick", "q_0", "q_1"] and len(header) == rec.rows.shape[1]
    np.testing.assert_array_equal(np.loadtxt(out, delimiter=",", skiprows=1), rec.rows)


def test_an_existing_file_is_never_overwritten_and_a_failed_export_leaves_nothing(session, tmp_path, monkeypatch):
    folder, _, _ = session
    target = tmp_path / "kept.mot"
    target.write_text("the clinician's file")
    with pytest.raises(ExportError, match="never overwrite"):
        export_recording(folder, "mot", target)
    assert target.read_text() == "the clinician's file"

    def broken(*_):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(export_module, "write_mot", broken)
    with pytest.raises(OSError, match="No space"):
        export_recording(folder, "mot", tmp_path / "new.mot")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.mot"], "no partial file, no temporary file"


def test_a_recording_with_dropped_rows_is_refused(session, tmp_path):
    """Rows the recorder dropped leave gaps in the ticks: an export needs every sample, so it says so."""
    folder, _, _ = session
    rows = load_recording(folder).rows
    (tmp_path / "gappy.rows").write_bytes(np.concatenate([rows[:499], rows[500:1199]]).tobytes())
    (tmp_path / "gappy.events.jsonl").write_bytes((folder / "session.events.jsonl").read_bytes())
    meta = json.loads((folder / "session.json").read_text())
    meta["rows"], meta["dropped_rows"] = 1198, 1
    (tmp_path / "gappy.json").write_text(json.dumps(meta))
    with pytest.raises(ExportError, match="1 gaps"):
        export_recording(tmp_path / "gappy.json", "c3d")
    assert not (tmp_path / "gappy.c3d").exists()


def test_a_folder_must_hold_exactly_one_recording(session, tmp_path):
    with pytest.raises(ExportError, match="exactly one recording"):
        export_recording(tmp_path, "c3d")


def test_events_alternate_and_ignore_a_phase_that_jitters_back():
    t = np.arange(8) * 0.1
    phase = np.array([0.50, 0.58, 0.60, 0.585, 0.61, 0.99, 0.01, 0.02])
    events = foot_events(t, phase, 0.59)
    assert [(round(e.time, 1), e.label) for e in events] == [(0.2, FOOT_OFF_LABEL), (0.6, FOOT_STRIKE)]


def test_the_command_line_writes_the_export_and_refuses_a_second(session, tmp_path, capsys):
    folder, _, _ = session
    out = tmp_path / "cli.c3d"
    assert cli(["export", str(folder), "--format", "c3d", "--out", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert ezc3d.c3d(str(out))["data"]["points"].shape[1] == 4
    assert cli(["export", str(folder), "--format", "c3d", "--out", str(out)]) == 2
    assert "never overwrite" in capsys.readouterr().err


def test_a_part_of_the_session_exports_with_its_own_clock(session, tmp_path, capsys):
    """``--from 5 --to 12``: the samples of that part, times from its start, its events only; a long session's C3D
    is exported that way (a C3D file holds at most 65535 frames, 10.9 min at 100 Hz)."""
    folder, rec, _ = session
    out = tmp_path / "part.mot"
    assert cli(["export", str(folder), "--format", "mot", "--from", "5", "--to", "12", "--out", str(out)]) == 0
    _, header, _, table = read_mot(out)
    t = rec.column("t") - rec.column("t")[0]
    part = (t >= 5.0 - 1e-9) & (t < 12.0 - 1e-9)
    assert int(header["nRows"]) == part.sum() == 7000
    np.testing.assert_allclose(table[:, 0], t[part] - 5.0, atol=1e-8)
    np.testing.assert_allclose(table[:, 3], -np.degrees(rec.column("q")[part, 1]), atol=1e-6)
    whole = ezc3d.c3d(str(export_recording(folder, "c3d", tmp_path / "whole.c3d")))["parameters"]["EVENT"]
    cut = ezc3d.c3d(str(export_recording(folder, "c3d", tmp_path / "cut.c3d", window=(5.0, 12.0))))["parameters"]
    times = whole["TIMES"]["value"][1]
    inside = times[(times >= 5.0) & (times < 12.0)]
    np.testing.assert_allclose(cut["EVENT"]["TIMES"]["value"][1], inside - 5.0, atol=2e-3)
    assert cli(["export", str(folder), "--format", "mot", "--from", "30", "--out", str(tmp_path / "x.mot")]) == 2
    assert "nothing to export" in capsys.readouterr().err


def test_a_session_longer_than_a_c3d_file_holds_is_refused_with_the_way_out(tmp_path):
    from exoffc_core.records.c3d_file import MAX_FRAMES, write_c3d
    from exoffc_core.records.session_data import SessionData

    n = (MAX_FRAMES + 1) * 10
    zero, zeros2 = np.zeros(n), np.zeros((n, 2))
    data = SessionData(time=np.arange(n) * 1e-3, rate_hz=1000.0, side="right", hip_flexion=zero, knee_flexion=zero,
                       hip_flexion_moment=zero, knee_flexion_moment=zero, hip=zeros2, knee=zeros2, foot=zeros2,
                       path_point=zeros2, field_force=zeros2, deviation=zero, events=(), thigh_length=0.494,
                       shank_length=0.405)  # fmt: skip
    with pytest.raises(ExportError, match=r"at most 65535 \(10.9 min\); export the session in parts"):
        write_c3d(data, tmp_path / "long.c3d")
    assert not (tmp_path / "long.c3d").exists()
