"""The session report of a recorded 2-minute simulated session: every section with the right figures (cycles
counted from the phase independently, duration, the change list equal to the event log's), no external
reference in the HTML, a PDF that renders (pdftoppm) to its four A4 pages, the patient's earlier sessions."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from exoffc_core.records.report import ReportError, write_report
from exoffc_core.records.session_folders import append_index, new_session_folder
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.loop_recording import LoopRecording
from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop
from exoffc_core.runtime.recording_file import load_recording
from exoffc_core.runtime.telemetry import column

CHROMIUM = "/usr/bin/chromium"
PATIENT = {"name": "p-007", "patient_id": "P007"}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """2 minutes through the loop, recorded as the dashboard records; a gain edit, a level, a note, a mark and a
    fault (reset and re-armed) on the way. Returns (session folder, the loop's journal events)."""
    import datetime as dt

    root = tmp_path_factory.mktemp("sessions")
    folder = new_session_folder(root, "p-007", dt.datetime(2026, 12, 25, 9, 0, tzinfo=dt.UTC))
    loop = build_loop(LoopConfig(history_seconds=130.0), clock=FakeClock())
    client = InThreadClient(loop, start=False)
    loop.run_for(0.5)
    rec = LoopRecording(client, folder, "session", {"preset": PATIENT, "session_started": "2026-12-25T09:00:00+00:00"},
                        poll_interval=0.01).start()  # fmt: skip

    def at(t: float, command: C.Command | None = None) -> None:
        while loop.loop_time < t:
            loop.run_for(min(0.5, t - loop.loop_time))
        if command is not None:
            loop.submit(command)

    at(30.5, C.SetGains(loop.controller.gains.replace(tangential_push=40.0), sender="client-1"))
    at(45.5, C.Note(text="knee strap adjusted", sender="client-2"))
    at(60.5, C.SetAssistance(0.6, sender="client-1"))
    at(75.5, C.Note(label="fatigue", sender="client-1"))
    at(90.5)
    loop.fault = "injected for the test"
    at(91.0, C.ResetFault(sender="client-1"))
    loop.submit(C.Arm(sender="client-1"))
    at(120.5)
    rec.stop()
    return folder, loop.journal.since(0).events


def test_the_report_has_every_section_with_the_figures_of_the_recording(session, tmp_path):
    folder, journal = session
    report = write_report(folder, tmp_path / "report.html")
    s, page = report.summary, report.html.read_text()
    rows = load_recording(folder).rows
    assert s.duration_s == pytest.approx(120.0, abs=0.002) and s.patient_id == "P007"
    # Completed gait cycles, counted independently: in each stretch of the unwrapped phase σ (the fault breaks it:
    # σ is not computed while disarmed and starts afresh after), the whole laps σ gained.
    sigma = column(rows, "s")
    length = load_recording(folder).settings["path"]["length_m"]
    finite = np.isfinite(sigma)
    starts = np.flatnonzero(finite & ~np.concatenate([[False], finite[:-1]]))
    ends = np.flatnonzero(finite & ~np.concatenate([finite[1:], [False]]))
    assert len(starts) == 2, "the fault splits the session in two stretches"
    laps = sum(int(np.floor((sigma[a : b + 1].max() - sigma[a]) / length)) for a, b in zip(starts, ends))
    assert len(s.cycles) == laps and laps > 30
    # The change list is the log's changes, in order, at their times and with their senders.
    changes = [(e["kind"], e["sender"]) for e in journal if e["kind"] in ("SetGains", "SetAssistance")]
    assert [(c.who, c.what) for c in s.changes] == [("client-1", "K_ft 50 → 40 N"),
                                                    ("client-1", "field level → 60 %")]  # fmt: skip
    assert [c[1] for c in changes] == ["client-1", "client-1"]
    assert [round(c.t) for c in s.changes] == [30, 60]
    assert [(n.who, n.what) for n in s.notes] == [("client-2", "knee strap adjusted"), ("client-1", "[fatigue]")]
    assert [e.what for e in s.safety] == ["fault: injected for the test", "fault reset", "armed", "fault cleared"]
    # The page says so.
    for heading in ("Session", "Changes of gains and levels", "Per-cycle trends", "Gait: hip and knee flexion",
                    "Faults and stops", "Notes and marks", "Progress across sessions"):  # fmt: skip
        assert f"<h2>{heading}" in page, heading
    facts = dict(re.findall(r"<tr><td>([^<]*)</td><td>([^<]*)</td></tr>", page))
    assert facts["Gait cycles completed"] == str(laps) and facts["Duration"] == "2:00.0"
    assert facts["Patient (pseudonymous id)"] == "P007" and facts["Preset"] == "p-007"
    assert facts["Recording"] == f"{len(rows)} rows at 1000 Hz, 0 dropped"
    for text in ("K_ft 50 → 40 N", "field level → 60 %", "knee strap adjusted", "[fatigue]",
                 "fault: injected for the test", "2025" if False else "2026-12-25 09:00:00 UTC"):  # fmt: skip
        assert text in page, text
    assert page.count("<svg") == 2  # the trends and the gait (no earlier session: no progress figure)
    # the figures the index keeps: over the cycles that have them (the one the fault cut has a NaN RMS)
    rms = [c.rms_abs_d for c in s.cycles]
    figures = s.figures()
    assert figures["cycles"] == laps and figures["median_rms_mm"] == pytest.approx(1e3 * np.nanmedian(rms), abs=1e-4)
    assert figures["duration_s"] == pytest.approx(120.0, abs=0.002)
    # the first and the last minute's gait: whole cycles each, the leg within a few degrees of its reference
    for curves in (s.first_minute, s.last_minute):
        assert curves is not None and curves.cycles > 15
        assert np.nanmax(np.abs(curves.knee - curves.knee_reference)) < 8.0


def test_the_html_fetches_nothing(session, tmp_path):
    folder, _ = session
    page = write_report(folder, tmp_path / "r.html").html.read_text()
    refs = re.findall(r'(?:src|href)\s*=\s*["\']([^"\']*)', page)
    assert refs and all(r.startswith("#") for r in refs), [r for r in refs if not r.startswith("#")][:5]
    assert not re.search(r"<(link|script|iframe|object|embed)\b", page, re.I)
    assert not re.search(r"url\((?!#)", page) and "@import" not in page


def test_the_pdf_renders_to_its_four_a4_pages(session, tmp_path):
    folder, _ = session
    report = write_report(folder, tmp_path / "r.html", pdf=True, browser=CHROMIUM)
    assert report.pdf == tmp_path / "r.pdf" and report.pdf.read_bytes().startswith(b"%PDF")
    subprocess.run([shutil.which("pdftoppm") or "pdftoppm", "-r", "30", "-png", str(report.pdf),
                    str(tmp_path / "page")], check=True, timeout=120)  # fmt: skip
    pages = sorted(tmp_path.glob("page-*.png"))
    assert len(pages) == 4
    info = subprocess.run(["pdfinfo", str(report.pdf)], capture_output=True, text=True, check=True).stdout
    width, height = map(float, re.search(r"Page size:\s+([\d.]+) x ([\d.]+) pts", info).groups())
    assert (width, height) == pytest.approx((595.3, 841.9), abs=1.0)  # A4
    assert all(p.stat().st_size > 2_000 for p in pages)


def test_a_report_never_overwrites_and_a_missing_recording_is_a_clear_error(session, tmp_path):
    folder, _ = session
    out = tmp_path / "kept.html"
    out.write_text("the clinician's file")
    with pytest.raises(ReportError, match="never overwrites"):
        write_report(folder, out)
    assert out.read_text() == "the clinician's file"
    with pytest.raises(ReportError, match="exactly one recording"):
        write_report(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.html"]


def test_the_patients_earlier_sessions_make_the_progress_trend(session, tmp_path):
    folder, _ = session
    root = tmp_path / "sessions"
    copy = root / "p-007" / folder.name
    shutil.copytree(folder, copy)
    for day, rms in ((20, 2.4), (22, 1.6)):
        append_index(root, "p-007", {"started": f"2026-12-{day}T09:00:00+00:00", "folder": f"2026-12-{day}T09-00-00Z",
                                     "recorded": True, "figures": {"duration_s": 600.0, "cycles": 200,
                                     "median_rms_mm": rms, "mean_field_level": 0.9, "robot_share": 0.8}})  # fmt: skip
    append_index(root, "p-007", {"started": "2026-12-26T09:00:00+00:00", "folder": "later", "figures": {}})
    report = write_report(copy, tmp_path / "r.html")
    page = report.html.read_text()
    progress = page[page.index("<h2>Progress across sessions") :]
    assert progress.count("<tr>") == 1 + 3  # the header, two earlier sessions, this one; not the later one
    assert "2.40" in progress and "1.60" in progress and "(this one)" in progress
    assert progress.count("<svg") == 1


def test_exoffc_report_on_the_command_line(session, tmp_path):
    folder, _ = session
    out = tmp_path / "cli.html"
    r = subprocess.run([sys.executable, "-m", "exoffc_core.cli.main", "report", str(folder), "--out", str(out)],
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert f"wrote {out}" in r.stdout and "2 changes, 2 notes and marks" in r.stdout
    bad = subprocess.run([sys.executable, "-m", "exoffc_core.cli.main", "report", str(tmp_path / "none.json")],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert bad.returncode == 2 and "exoffc report: error:" in bad.stderr
    assert json.loads((folder / "session.json").read_text())["settings"]["preset"] == PATIENT
