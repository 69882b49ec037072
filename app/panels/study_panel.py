"""One browser's Studies tab: pick a study, a gain set and a patient, read the study's figures, replay it in 3D.

Browsing is every browser's own (per-client handles); Replay is the holder's, on the simulated
leg (``StudyReplay.check``). Callbacks run on viser's thread pool: each reads the current
selection under this panel's lock, asks ``StudyReplay``, and reports its own outcome.
"""

from __future__ import annotations

import logging
import threading

import viser

from app.logic.session import Outcome
from app.logic.study_replay import StudyReplay

log = logging.getLogger(__name__)

NO_STUDY = "(no study)"
"""The dropdown's only option when the directory holds none (viser needs one)."""


class StudyPanel:
    """The Studies tab of one browser (built inside that tab)."""

    def __init__(self, client: viser.ClientHandle, replay: StudyReplay) -> None:
        self.client, self.replay, self.id = client, replay, client.client_id
        self._lock = threading.RLock()
        gui = client.gui
        names = tuple(replay.studies())
        self.where = gui.add_markdown(f"Studies in `{replay.root}` (each a directory written by `exoffc sweep --out`).")
        self.study = gui.add_dropdown("Study", names or (NO_STUDY,))
        self.relist = gui.add_button("Refresh list", icon=viser.Icon.REFRESH)
        self.gain = gui.add_dropdown("Gain set", (NO_STUDY,))
        self.patient = gui.add_number("Patient number", 0, min=0, step=1)
        self.figures = gui.add_markdown("")
        self.go = gui.add_button("Replay in 3D", icon=viser.Icon.PLAYER_PLAY,
                                 hint="rebuild the simulated session as the study ran this patient")  # fmt: skip
        self.outcome = gui.add_markdown("")
        self.note = ""
        """This browser's last refusal or progress line, shown until its next attempt."""
        self.study.on_update(lambda e: self._study_changed())
        self.gain.on_update(lambda e: self._show())
        self.patient.on_update(lambda e: self._show())
        self.relist.on_click(lambda e: self._relist())
        self.go.on_click(lambda e: self._replay())
        self.dirty = False
        """Set by a callback: the frame thread refreshes the outcome line at its next frame."""
        self._study_changed()
        self.refresh()

    # -- callbacks (viser's thread pool) -------------------------------------------------------
    def _relist(self) -> None:
        with self._lock:
            names = tuple(self.replay.studies()) or (NO_STUDY,)
            if tuple(self.study.options) != names:
                self.study.options = names  # a vanished selection moves to the first (its callback reloads)
            self._study_changed()

    def _study_changed(self) -> None:
        with self._lock:
            name = str(self.study.value)
            if name == NO_STUDY:
                self.gain.options = (NO_STUDY,)
                self.figures.content = (f"No study in `{self.replay.root}` yet: write one with "
                                        "`exoffc sweep ... --out DIR/NAME`, then Refresh list.")  # fmt: skip
                return
            loaded = self.replay.load(name)
            if loaded.study is None:
                self.figures.content = f"❌ {loaded.outcome.message}"
                return
            labels = loaded.study.gain_labels
            if tuple(self.gain.options) != labels:
                self.gain.options = labels
            self.patient.max = loaded.study.size - 1
            if not isinstance(self.patient.value, (int, float)) or not 0 <= self.patient.value < loaded.study.size:
                self.patient.value = 0  # type: ignore[misc]  # viser 1.1.1 types value read-only; assigning it is its API
            self._show()

    def _show(self) -> None:
        with self._lock:
            name, gain = str(self.study.value), str(self.gain.value)
            if name == NO_STUDY:
                return
            text = self.replay.row_text(name, gain, self.patient.value)
            if self.figures.content != text:
                self.figures.content = text

    def _replay(self) -> None:
        with self._lock:
            name, gain, index = str(self.study.value), str(self.gain.value), self.patient.value
        self.note = f"Starting the replay of patient {index}… (a new loop process)"
        self.dirty = True
        try:
            outcome = self.replay.replay(self.id, name, gain, index)
        except Exception as exc:  # viser would only print it
            log.exception("replay failed")
            outcome = Outcome(False, f"{type(exc).__name__}: {exc}")
        self.note = "" if outcome.ok else f"❌ **Replay refused**: {outcome.message}"
        if outcome.ok:
            self.client.add_notification("Replay", f"patient {index} under {gain}", auto_close_seconds=4.0)
        else:
            self.client.add_notification("Replay refused", outcome.message, auto_close_seconds=10.0, color="red")
        self.dirty = True  # the frame thread shows the outcome

    # -- from the frame loop (1 Hz) and after an action ----------------------------------------
    def refresh(self) -> None:
        """Who may replay, and the outcome line (this browser's note, else the last replay of anyone)."""
        self.dirty = False
        session = self.replay.session
        self.go.disabled = not session.can_edit(self.id) or session.status.on_hardware or self.replay.busy
        last = self.replay.last
        if self.note:
            text = self.note
        elif last is not None and last.ok:
            text = f"✓ {last.message}"
        else:
            text = ""
        if not session.can_edit(self.id):
            text = "Read-only: take control to replay a patient." + (f"\n\n{text}" if text else "")
        elif session.status.on_hardware:
            text = "On hardware: a replay runs the simulated leg (switch the source in the Hardware tab)."
        if self.outcome.content != text:
            self.outcome.content = text
