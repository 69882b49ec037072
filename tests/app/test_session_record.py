"""The dashboard's session record without a browser: a running loop recorded by default into the preset's folder,
notes and marks in its event log with their sender, recording turned off (logged), a disk without room, the index."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from exoffc_app.logic.session import Session
from exoffc_app.logic.session_record import SessionRecord
from exoffc_core.records.session_folders import read_index, unfiled_sessions
from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop
from exoffc_core.runtime.recording_file import load_recording

HOLDER, WATCHER = 1, 2


@pytest.fixture
def session():
    client = InThreadClient(build_loop(LoopConfig(history_seconds=5.0)))
    try:
        s = Session(client)
        s.connect(HOLDER)  # the first to connect holds control
        s.connect(WATCHER)
        yield s
    finally:
        client.close()


def record_of(session, root, **options) -> SessionRecord:
    preset = {"name": "p-007", "patient_id": "P007", "leg_side": "left"}
    return SessionRecord(session, root, lambda: preset, ("fatigue", "pain reported"), **options)


def test_a_session_is_recorded_by_default_with_its_notes_marks_and_who_wrote_them(session, tmp_path):
    rec = record_of(session, tmp_path)
    rec.begin("the dashboard started")
    folder = rec.folder
    assert folder is not None and folder.parent == tmp_path / "p-007" and folder.name.endswith("Z")
    time.sleep(0.3)
    assert rec.note(WATCHER, "  knee strap loosened  ").ok  # any browser may write a note
    assert rec.mark(HOLDER, "fatigue").ok
    assert not rec.mark(HOLDER, "bored").ok and not rec.note(HOLDER, "   ").ok and not rec.note(HOLDER, "x" * 501).ok
    assert "● Recording to" in rec.describe()
    assert not rec.end(WATCHER).ok  # ending is the holder's
    time.sleep(0.3)
    outcome = rec.end(HOLDER)
    assert outcome.ok and str(folder) in outcome.message and not rec.running
    got = load_recording(folder)
    assert got.finished and got.meta["dropped_rows"] == 0
    np.testing.assert_array_equal(np.diff(got.column("tick")), 1.0)
    assert got.settings["preset"] == {"name": "p-007", "patient_id": "P007", "leg_side": "left"}
    assert got.settings["code_version"]["package"] == "0.1.0" and "display_name" not in json.dumps(got.settings)
    notes = [(e["sender"], e["detail"]["command"]["text"], e["detail"]["command"]["label"]) for e in got.events
             if e["kind"] == "Note"]  # fmt: skip
    assert notes == [("client-2", "knee strap loosened", ""), ("client-1", "", "fatigue"),
                     ("client-1", "session ended", "session end")]  # fmt: skip
    t_note = next(e["t"] for e in got.events if e["kind"] == "Note")
    assert got.column("t")[0] < t_note < got.column("t")[-1]  # on the recording's own clock
    (entry,) = read_index(tmp_path, "p-007")
    assert entry["recorded"] and entry["folder"] == folder.name and entry["rows"] == len(got.rows)
    assert entry["why_ended"] == "ended by client-1" and entry["dropped_rows"] == 0
    # filed: its report in its folder (the note and the mark in it), its figures in the index
    assert rec.report == folder / "session-report.html" and entry["report"] == "session-report.html"
    page = rec.report.read_text()
    assert "knee strap loosened" in page and "[fatigue]" in page and "P007" in page
    assert entry["figures"]["duration_s"] == pytest.approx(len(got.rows) / 1000.0, abs=1e-3)
    # the gait lab's exports of it, made once in its folder
    outcome, c3d = rec.export_last("c3d")
    assert outcome.ok and c3d == folder / "session.c3d" and c3d.stat().st_size > 10_000
    again = rec.export_last("c3d")[1]
    assert again == c3d and again.stat().st_mtime == c3d.stat().st_mtime
    assert rec.export_last("mot")[1].read_text().startswith("session")
    assert not rec.export_last("xlsx")[0].ok


def test_recording_turned_off_is_logged_in_the_recording_and_the_index(session, tmp_path):
    rec = record_of(session, tmp_path)
    rec.begin("the dashboard started")
    folder = rec.folder
    assert not rec.set_recording(WATCHER, False).ok and rec.recording is not None
    time.sleep(0.2)
    assert rec.set_recording(HOLDER, False).ok
    assert rec.recording is None and rec.running and rec.describe() == "Not recording: turned off by client-1."
    got = load_recording(folder)
    assert got.finished and got.events[-1]["detail"]["command"]["label"] == "recording off"
    assert rec.note(HOLDER, "not recorded, still logged by the loop").message.endswith("(the session is not recorded)")
    rec.end(HOLDER)
    (entry,) = read_index(tmp_path, "p-007")
    assert entry["recording_turned_off_by"] == "client-1" and entry["recorded"] is False
    rec.begin("the next patient")  # off holds for the sessions after, until turned on
    assert rec.recording is None
    assert rec.set_recording(HOLDER, True).ok and rec.recording is not None and rec.folder != folder
    rec.close()  # the session it ends is filed on a thread of its own; close waits for it
    entries = read_index(tmp_path, "p-007")
    assert [e["recorded"] for e in entries] == [False, False, True]
    assert (tmp_path / "p-007" / entries[-1]["folder"] / "session-report.html").is_file()
    assert "figures" in entries[-1] and "figures" not in entries[0]


def test_a_disk_without_room_leaves_the_session_unrecorded_and_says_so(session, tmp_path):
    rec = record_of(session, tmp_path, min_free_bytes=2**62)
    rec.begin("the dashboard started")
    assert rec.running and rec.recording is None
    assert rec.describe().startswith("⚠ the session is not recorded: only") and "free some space" in rec.describe()
    assert rec.mark(HOLDER, "pain reported").ok
    rec.end(HOLDER)
    (entry,) = read_index(tmp_path, "p-007")
    assert entry["recorded"] is False
    assert [p.name for p in (tmp_path / "p-007").iterdir() if p.is_dir() and any(p.iterdir())] == []


def test_without_a_sessions_folder_nothing_is_recorded_and_the_panel_says_so(session):
    rec = record_of(session, None)
    rec.begin("the dashboard started")
    assert rec.recording is None and rec.describe() == "Sessions are not recorded (no sessions folder)."
    assert rec.export_last("c3d")[0].message == "no recorded session has ended yet: end the session first"
    assert not rec.set_recording(HOLDER, True).ok
    assert rec.end(HOLDER).ok


CRASHING_DASHBOARD = """
import sys, time
from pathlib import Path
from exoffc_app.logic.session import Session
from exoffc_app.logic.session_record import SessionRecord
from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop
session = Session(InThreadClient(build_loop(LoopConfig(history_seconds=5.0))))
session.connect(1)
rec = SessionRecord(session, Path(sys.argv[1]), lambda: {"name": "p-007", "patient_id": "P007", "leg_side": "left"})
rec.begin("the dashboard started")
time.sleep(1.5)
print(rec.folder, flush=True)
time.sleep(120)
"""


def test_a_session_left_behind_by_a_killed_dashboard_is_filed_at_the_next_start(session, tmp_path):
    """A dashboard killed (SIGKILL) mid-session leaves a recording without its last sidecar, report or index line;
    the next dashboard on the same folder files it: the report says it was cut short, the index says why."""
    proc = subprocess.Popen([sys.executable, "-c", CRASHING_DASHBOARD, str(tmp_path)], stdout=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        folder = Path(proc.stdout.readline().strip())  # type: ignore[union-attr]
        assert folder.parent == tmp_path / "p-007", folder
        # While it records, its folder is not taken: its files change every poll.
        assert unfiled_sessions(tmp_path, "session", quiet_s=5.0) == []
    finally:
        proc.kill()
        proc.wait(30)
    assert not (folder / "session-report.html").exists() and read_index(tmp_path, "p-007") == []
    assert not load_recording(folder).finished
    rec = record_of(session, tmp_path)
    assert rec.file_left_behind(quiet_s=0.0) == [folder]
    for thread in rec._filing:
        thread.join(60)
    (entry,) = read_index(tmp_path, "p-007")
    assert entry["folder"] == folder.name and entry["why_ended"].startswith("not ended: the dashboard stopped")
    assert entry["report"] == "session-report.html" and entry["finished"] is False
    assert entry["figures"]["duration_s"] > 1.0 and entry["started"] is not None
    assert "cut short" in (folder / "session-report.html").read_text()
    # Filed once: the next start finds nothing more to file, and nothing was overwritten.
    before = (folder / "session-report.html").read_bytes()
    assert record_of(session, tmp_path).file_left_behind(quiet_s=0.0) == []
    assert (folder / "session-report.html").read_bytes() == before and len(read_index(tmp_path, "p-007")) == 1
