"""The dashboard's session record: every session recorded by default, notes and marks, the session's end.

A session begins when the dashboard starts, when a preset of another name is loaded and when the loop is rebuilt
(another leg, path or source), and ends with "End session", the next begin, or the dashboard's close. While it
runs, and unless the holder turned recording off for it, ``LoopRecording`` records the loop from this process
(the loop's own process does nothing for it) into ``session_folders.new_session_folder``. Turning recording off
is logged in the recording (a note, before it stops) and in the preset's session index; a session not recorded
is in the index too. A disk that fills stops the recording, never the loop: the panel says why.

Notes and one-click marks (the labels ``marks``) reach the loop as ``commands.Note``, so they are in its event
log at the tick they arrive, in the recording and in the report. Any connected browser may write one (a note
changes no setting); starting, ending and turning recording off are the holder's.
"""

from __future__ import annotations

import datetime as dt
import logging
import threading
from collections.abc import Callable
from pathlib import Path

from exoffc_app.logic.session import Outcome, Session
from exoffc_core.errors import ExoffcError
from exoffc_core.records.export import FORMATS, export_recording
from exoffc_core.records.report import write_report
from exoffc_core.records.session_folders import append_index, new_session_folder, read_index, unfiled_sessions
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop_recording import LoopRecording
from exoffc_core.runtime.recording_file import ROW_BYTES

log = logging.getLogger(__name__)

DEFAULT_MARKS = ("fatigue", "strap adjusted", "pain reported", "spasticity", "good step")
"""The one-click marks offered unless ``exoffc serve --marks`` names others."""
RECORDING_NAME = "session"
REPORT_NAME = "session-report.html"
EXPORT_SUFFIX = {"c3d": ".c3d", "mot": ".mot", "csv": ".csv"}
FILING_WAIT_S = 120.0
"""[s] the dashboard's close waits for the reports of the sessions it ended to be written."""
LEFT_BEHIND_QUIET_S = 60.0
"""[s] a session folder whose files have not changed for this long, with no index line, was left behind (a
recording under way writes every ``POLL_INTERVAL``; another dashboard's session on the same folder is not taken)."""
LEFT_BEHIND_WHY = "not ended: the dashboard stopped without ending it (filed when it started again)"


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class SessionRecord:
    """The session's recording, notes and marks for all browsers.

    Args:
        session: The control session (its client is the loop to record).
        root: The sessions' folder (None: sessions are not recorded, and the panel says so).
        preset: Returns the name, the pseudonymous patient id and the leg's side of the preset the session runs
            (``{"name", "patient_id", "leg_side"}``): what the recording keeps of it.
        marks: The labels of the one-click marks.
        recorder_options: Passed to ``Recorder`` (``min_free_bytes`` ...).
    """

    def __init__(self, session: Session, root: Path | None, preset: Callable[[], dict[str, str]],
                 marks: tuple[str, ...] = DEFAULT_MARKS, **recorder_options) -> None:  # fmt: skip
        for m in marks:
            C.Note(label=m)  # each label a note's label can be (printable, short)
        self.session, self.root, self.preset, self.marks = session, root, preset, tuple(marks)
        self._options = recorder_options
        self._lock = threading.RLock()
        self.recording: LoopRecording | None = None
        self.folder: Path | None = None
        self.started: dt.datetime | None = None
        self.running = False
        """A session is under way (recorded or not)."""
        self.record_on = root is not None
        """The next session is recorded (the holder may turn it off for the session)."""
        self.off_by: str | None = None
        self.warning = ""
        """Why recording could not start or stopped itself ("" when none)."""
        self.ended: list[Path] = []
        """The folders of the sessions ended, oldest first."""
        self.report: Path | None = None
        """The report of the session ended last (None: none yet, or it could not be written)."""
        self._filing: list[threading.Thread] = []
        self.revision = 0

    # -- begin and end -----------------------------------------------------------------------------
    def begin(self, why: str) -> None:
        """Begin a session (ending the one under way), recorded unless recording is off for it."""
        with self._lock:
            self._end(f"a new session began: {why}")
            self.started, self.running, self.warning, self.off_by = _now(), True, "", None
            self.revision += 1
            if self.record_on:
                self._start_recording()
            log.info("session begun (%s): %s", why, self.folder or "not recorded")

    def _start_recording(self) -> None:
        if self.root is None or self.started is None:
            return
        preset = self.preset()
        try:
            self.folder = new_session_folder(self.root, preset["name"], self.started)
            extra = {"preset": dict(preset), "recorded_by": "exoffc dashboard",
                     "session_started": self.started.isoformat()}  # fmt: skip
            self.recording = LoopRecording(self.session.client, self.folder, RECORDING_NAME, extra,
                                           **self._options).start()  # fmt: skip
        except (ExoffcError, OSError) as exc:
            self.recording = None
            self.warning = f"the session is not recorded: {exc}"
            log.warning("%s", self.warning)

    def end(self, client_id: int) -> Outcome:
        """The holder ends the session: the recording's files are finished and the session is in the index."""
        if not self.session.can_edit(client_id):
            return Outcome(False, "read-only: take control to end the session")
        with self._lock:
            if not self.running:
                return Outcome(False, "no session is under way")
            self._note(C.Note("session ended", label="session end", sender=f"client-{client_id}"))
            self.report = None
            folder = self._end(f"ended by client-{client_id}", wait=True)
        if folder is None:
            return Outcome(True, "session ended (not recorded)")
        if self.report is None:
            return Outcome(True, f"session ended; recorded in {folder}; {self.warning}")
        return Outcome(True, f"session ended; recorded in {folder}, its report is {self.report.name}")

    def _end(self, why: str, wait: bool = False) -> Path | None:
        """End the session under way: its recording finished, then (on a thread of its own unless ``wait``) its
        report written into its folder and its line, with the report's figures, added to the preset's index."""
        if not self.running:
            return None
        rec, folder = self.recording, self.folder
        self.running, self.recording = False, None
        entry: dict = {"started": self.started.isoformat() if self.started else None, "ended": _now().isoformat(),
                       "why_ended": why, "recorded": rec is not None,
                       "folder": folder.name if folder else None}  # fmt: skip
        if rec is not None:
            try:
                rec.stop()
            except ExoffcError as exc:
                self.warning = f"the recording's last files could not be written: {exc}"
                log.warning("%s", self.warning)
            entry.update(rows=rec.recorder.rows_written, dropped_rows=rec.recorder.dropped_rows,
                         stop_reason=rec.stop_reason)  # fmt: skip
        if self.off_by is not None:
            entry["recording_turned_off_by"] = self.off_by
        recorded = folder if rec is not None else None
        if recorded is not None:
            self.ended.append(recorded)
        self.folder = None
        self.revision += 1
        if self.root is not None:
            job = (self.preset()["name"], entry, recorded)
            if wait:
                self._file(*job)
            else:  # a rebuild or a preset's load ends the session: the frame thread must not wait for the report
                thread = threading.Thread(target=self._file, args=job, name="exoffc-session-filing")
                thread.start()
                self._filing.append(thread)
        return recorded

    def _file(self, preset_name: str, entry: dict, folder: Path | None) -> None:
        """The session's report (if recorded) and its index line."""
        if folder is not None:
            try:
                report = write_report(folder, folder / REPORT_NAME)
                entry.update(report=REPORT_NAME, figures=report.summary.figures())
                self.report = report.html
            except (ExoffcError, OSError) as exc:
                entry["report_error"] = str(exc)
                self.warning = f"the session's report could not be written: {exc}"
                log.warning("%s", self.warning)
        try:
            append_index(self.root, preset_name, entry)  # type: ignore[arg-type]  # _end files only with a root
        except (ExoffcError, OSError) as exc:
            self.warning = f"the session index could not be written: {exc}"
            log.warning("%s", self.warning)

    def file_left_behind(self, quiet_s: float = LEFT_BEHIND_QUIET_S) -> list[Path]:
        """File, on a thread, the sessions a dashboard that stopped without ending them left in the sessions'
        folder (``session_folders.unfiled_sessions``: a recording, no index line, no file changed for ``quiet_s``):
        each gets its report, which says the recording was cut short, and its index line, which says why. Returns
        their folders."""
        if self.root is None:
            return []
        try:
            left = unfiled_sessions(self.root, RECORDING_NAME, quiet_s)
        except OSError as exc:
            log.warning("the sessions left behind in %s could not be listed: %s", self.root, exc)
            return []
        if left:
            thread = threading.Thread(target=self._file_left, args=(left,), name="exoffc-session-filing-late")
            thread.start()
            self._filing.append(thread)
        return [folder for _, folder in left]

    def _file_left(self, left: list[tuple[str, Path]]) -> None:
        for preset_name, folder in left:
            entry: dict = {"started": None, "ended": None, "why_ended": LEFT_BEHIND_WHY, "recorded": True,
                           "folder": folder.name, "filed": _now().isoformat()}  # fmt: skip
            if (folder / REPORT_NAME).exists():
                entry["report"] = REPORT_NAME
            else:
                try:
                    report = write_report(folder, folder / REPORT_NAME)
                    entry.update(report=REPORT_NAME, figures=report.summary.figures(),
                                 started=report.summary.started_wall, finished=report.summary.finished)  # fmt: skip
                except (ExoffcError, OSError) as exc:
                    entry["report_error"] = str(exc)
                    log.warning("the report of %s, left behind, could not be written: %s", folder, exc)
            try:
                append_index(self.root, preset_name, entry)  # type: ignore[arg-type]  # only with a root
            except (ExoffcError, OSError) as exc:
                log.warning("the index line of %s, left behind, could not be written: %s", folder, exc)
            log.info("filed the session left behind in %s", folder)

    def close(self) -> None:
        """The dashboard closes: the session ends, and the sessions ended are filed (reports, index)."""
        with self._lock:
            self._end("the dashboard closed")
        for thread in self._filing:
            thread.join(FILING_WAIT_S)

    def rebuilding(self) -> None:
        """The loop is about to be rebuilt: the session ends (its recording finished while its loop still runs)."""
        with self._lock:
            self._end("the loop was rebuilt")

    # -- recording on and off ----------------------------------------------------------------------
    def set_recording(self, client_id: int, on: bool) -> Outcome:
        """The holder turns recording of this session on or off (off: logged, in the recording and the index)."""
        if not self.session.can_edit(client_id):
            return Outcome(False, "read-only: take control to change recording")
        with self._lock:
            if self.root is None:
                return Outcome(False, "no sessions folder: start the dashboard with --sessions-dir to record")
            if on == self.record_on:
                return Outcome(True, "recording is already " + ("on" if on else "off"))
            self.record_on = on
            self.revision += 1
            sender = f"client-{client_id}"
            if not on:
                self.off_by = sender
                self._note(C.Note("recording turned off for this session", label="recording off", sender=sender))
                rec, self.recording = self.recording, None
                if rec is not None:
                    rec.stop()
                return Outcome(True, "recording off for this session (logged)")
            if self.running and self.recording is None:
                self.begin(f"recording turned on by {sender}")
            return Outcome(True, "recording on")

    # -- notes and marks ---------------------------------------------------------------------------
    def note(self, client_id: int, text: str) -> Outcome:
        """A free-text note from any connected browser, at this tick."""
        text = text.strip() if isinstance(text, str) else text
        try:
            cmd = C.Note(text=text, sender=f"client-{client_id}")
        except ExoffcError as exc:
            return Outcome(False, str(exc))
        return self._note(cmd)

    def mark(self, client_id: int, label: str) -> Outcome:
        """A one-click mark (one of ``marks``) from any connected browser, at this tick."""
        if label not in self.marks:
            return Outcome(False, f"no mark {label!r}; the marks are {', '.join(self.marks)}")
        return self._note(C.Note(label=label, sender=f"client-{client_id}"))

    def _note(self, cmd: C.Note) -> Outcome:
        result = self.session.client.submit(cmd)
        if not result.accepted:
            return Outcome(False, f"the note did not reach the loop: {result.reason}")
        self.revision += 1
        what = f"mark {cmd.label!r}" if cmd.label else "note"
        unrecorded = "" if self.recording is not None else " (the session is not recorded)"
        return Outcome(True, f"{what} logged{unrecorded}")

    # -- exports -----------------------------------------------------------------------------------
    def export_last(self, fmt: str) -> tuple[Outcome, Path | None]:
        """The last session ended, as C3D, OpenSim .mot or CSV in its folder (``records.export``; made once, then
        the same file): the outcome and the file to offer."""
        if fmt not in FORMATS:
            return Outcome(False, f"no export format {fmt!r}; the formats are {', '.join(FORMATS)}"), None
        if not self.ended:
            return Outcome(False, "no recorded session has ended yet: end the session first"), None
        folder = self.ended[-1]
        out = folder / f"{RECORDING_NAME}{EXPORT_SUFFIX[fmt]}"
        if not out.exists():
            try:
                export_recording(folder, fmt, out)
            except (ExoffcError, OSError) as exc:
                return Outcome(False, f"the export failed: {exc}"), None
        return Outcome(True, f"{out.name} of the session in {folder}"), out

    # -- for the panels ----------------------------------------------------------------------------
    def sessions_of(self, preset_name: str) -> list[dict]:
        """The preset's sessions from its index, oldest first ([] without a sessions folder or index)."""
        if self.root is None:
            return []
        try:
            return read_index(self.root, preset_name)
        except (ExoffcError, OSError) as exc:
            log.warning("the session index of %s: %s", preset_name, exc)
            return []

    def describe(self) -> str:
        """One line for the panel: what is recorded where, or why not."""
        rec = self.recording
        if rec is not None and rec.running:
            size = rec.recorder.rows_written * ROW_BYTES
            dropped = rec.recorder.dropped_rows
            return (f"● Recording to `{self.folder}` ({size / 1e6:.1f} MB"
                    + (f", {dropped} rows dropped" if dropped else "") + ")")  # fmt: skip
        if rec is not None and rec.stop_reason:
            return f"⚠ {rec.stop_reason}"
        if self.warning:
            return f"⚠ {self.warning}"
        if self.root is None:
            return "Sessions are not recorded (no sessions folder)."
        if not self.running:
            return "No session under way: press New session."
        return f"Not recording: turned off by {self.off_by}." if self.off_by else "Not recording."
