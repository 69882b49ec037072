"""One browser's session controls (in the Presets tab): recording on or off, end or begin a session, notes and
one-click marks (``logic.session_record``)."""

from __future__ import annotations

import viser

from exoffc_app.logic.session import Outcome
from exoffc_app.logic.session_record import SessionRecord

EXPORTS = {"C3D": "c3d", "OpenSim .mot": "mot", "CSV": "csv"}
"""The export buttons' labels and formats (``records.export``)."""


class SessionPanel:
    """The session's record as one browser sees it (built inside its tab)."""

    def __init__(self, client: viser.ClientHandle, record: SessionRecord) -> None:
        self.client, self.record, self.id = client, record, client.client_id
        gui = client.gui
        self.synced = -1
        gui.add_markdown("**Session**")
        self.state = gui.add_markdown(record.describe())
        self.record_on = gui.add_checkbox("Record this session", record.record_on,
                                          hint="on by default; turning it off is logged")  # fmt: skip
        self.record_on.on_update(lambda e: self._report(record.set_recording(self.id, bool(self.record_on.value)),
                                                        "Recording"))  # fmt: skip
        self.end = gui.add_button("End session", icon=viser.Icon.PLAYER_STOP,
                                  hint="finish the recording; the session joins the patient's sessions")  # fmt: skip
        self.end.on_click(lambda e: self._end())
        self.new = gui.add_button("New session", icon=viser.Icon.PLAYER_PLAY)
        self.new.on_click(lambda e: self._begin())
        self.note_text = gui.add_text("Note", "", hint="a free-text note at this moment of the session")
        self.add_note = gui.add_button("Add note", icon=viser.Icon.NOTE)
        self.add_note.on_click(lambda e: self._note())
        self.marks = gui.add_button_group("Mark", record.marks, hint="a one-click mark at this moment")
        self.marks.on_click(lambda e: self._report(record.mark(self.id, str(e.target.value)), "Mark"))
        self.export = gui.add_button_group("Export last session", tuple(EXPORTS),
                                           hint="the last session ended, for the gait lab (a download)")  # fmt: skip
        self.export.on_click(lambda e: self._export(str(e.target.value)))
        self.holder_only = (self.record_on, self.end, self.new)
        self.dirty = False
        self.refresh(force=True)

    def _end(self) -> None:
        """End the session; its report (written into its folder) is offered to this browser as a download."""
        self.client.add_notification("End session", "finishing the recording and writing the report…",
                                     auto_close_seconds=3.0)  # fmt: skip
        outcome = self.record.end(self.id)
        self._report(outcome, "End session")
        report, folder = self.record.report, (self.record.ended[-1] if self.record.ended else None)
        if outcome.ok and report is not None and folder is not None and report.parent == folder:
            patient = self.record.preset()["patient_id"] or "patient"
            self.client.send_file_download(f"exoffc-{patient}-{folder.name}-report.html", report.read_bytes(),
                                           save_immediately=True)  # fmt: skip

    def _export(self, label: str) -> None:
        outcome, path = self.record.export_last(EXPORTS[label])
        self._report(outcome, "Export")
        if path is not None:
            patient = self.record.preset()["patient_id"] or "patient"
            self.client.send_file_download(f"exoffc-{patient}-{path.parent.name}{path.suffix}", path.read_bytes(),
                                           save_immediately=True)  # fmt: skip

    def _begin(self) -> None:
        if not self.record.session.can_edit(self.id):
            self._report(Outcome(False, "read-only: take control to begin a session"), "New session")
            return
        self.record.begin(f"New session pressed by client-{self.id}")
        self._report(Outcome(True, self.record.describe()), "New session")

    def _note(self) -> None:
        outcome = self.record.note(self.id, str(self.note_text.value))
        if outcome.ok:
            self.note_text.value = ""  # type: ignore[misc]  # viser 1.1.1 types value read-only; assigning it is its API
        self._report(outcome, "Note")

    def _report(self, outcome: Outcome, what: str) -> None:
        if outcome.ok:
            self.client.add_notification(what, outcome.message or "done", auto_close_seconds=4.0)
        else:
            self.client.add_notification(f"{what} refused", outcome.message, auto_close_seconds=8.0, color="red")
        self.dirty = True

    def refresh(self, force: bool = False) -> None:
        """Roles and the recording's state (1 Hz, and after an action)."""
        r = self.record
        self.dirty = False
        holds = r.session.can_edit(self.id)
        for h in self.holder_only:
            h.disabled = not holds
        self.end.disabled = not holds or not r.running
        text = r.describe()
        if self.state.content != text:
            self.state.content = text
        if force or self.synced != r.revision:
            self.synced = r.revision
            if bool(self.record_on.value) != r.record_on:
                self.record_on.value = r.record_on  # type: ignore[misc]  # viser 1.1.1 types value read-only; assigning it is its API
