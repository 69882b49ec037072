"""One browser's Studies tab: pick a study, a gain set and a patient, read the study's figures, replay it in 3D.

Browsing is every browser's own (per-client handles); Replay is the holder's, on the simulated
leg (``StudyReplay.check``). Callbacks run on viser's thread pool: each reads the current
selection under this panel's lock, asks ``StudyReplay`` (which reads the files), and keeps what
the tab should show as a ``StudyView``; the frame thread alone writes it into the handles.
"""

from __future__ import annotations

import dataclasses
import logging
import threading

import viser

from exoffc_app.logic.session import Outcome
from exoffc_app.logic.study_replay import StudyReplay

log = logging.getLogger(__name__)

NO_STUDY = "(no study)"
"""The dropdown's only option when the directory holds none (viser needs one)."""


@dataclasses.dataclass(frozen=True)
class StudyView:
    """What the tab shows for a selection, composed by a callback, written by the frame thread."""

    studies: tuple[str, ...]
    study: str
    gains: tuple[str, ...] | None = None
    """The gain sets' labels (None: leave the dropdown as it is)."""
    patient_max: int | None = None
    patient_reset: bool = False
    """Set the patient number back to 0 (it is outside the study)."""
    figures: str = ""


class StudyPanel:
    """The Studies tab of one browser (built inside that tab)."""

    def __init__(self, client: viser.ClientHandle, replay: StudyReplay) -> None:
        self.client, self.replay, self.id = client, replay, client.client_id
        self._lock = threading.RLock()
        """Serialises the callbacks (each reads the selection and may read a study's files)."""
        self._view_lock = threading.Lock()
        """Guards ``_view`` only: the frame thread never waits for a callback's file reading."""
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
        self.study.on_update(lambda e: self._compose())
        self.gain.on_update(lambda e: self._compose())
        self.patient.on_update(lambda e: self._compose())
        self.relist.on_click(lambda e: self._compose(relist=True))
        self.go.on_click(lambda e: self._replay())
        self.dirty = False
        """Set by a callback: the frame thread refreshes the tab at its next frame."""
        self._view: StudyView | None = None
        """What a callback composed and the frame thread has not shown yet."""
        self._compose()
        self.refresh()

    # -- callbacks (viser's thread pool) -------------------------------------------------------
    def _compose(self, relist: bool = False) -> None:
        """What the tab should show for the current selection (``relist``: read the directory again)."""
        with self._lock:
            names = (tuple(self.replay.studies()) or (NO_STUDY,)) if relist else tuple(self.study.options)
            name = str(self.study.value)
            if name not in names:
                name = names[0]  # the selection vanished: the first study, as the dropdown will show
            view = self._view_of(names, name)
            with self._view_lock:
                self._view = view
            self.dirty = True

    def _view_of(self, names: tuple[str, ...], name: str) -> StudyView:
        if name == NO_STUDY:
            return StudyView(names, name, gains=(NO_STUDY,), figures=(
                f"No study in `{self.replay.root}` yet: write one with "
                "`exoffc sweep ... --out DIR/NAME`, then Refresh list."))  # fmt: skip
        loaded = self.replay.load(name)
        if loaded.study is None:
            return StudyView(names, name, figures=f"❌ {loaded.outcome.message}")
        labels = loaded.study.gain_labels
        gain = str(self.gain.value) if str(self.gain.value) in labels else labels[0]
        index = self.patient.value
        outside = not isinstance(index, (int, float)) or not 0 <= index < loaded.study.size
        text = self.replay.row_text(name, gain, 0 if outside else index)
        return StudyView(names, name, labels, loaded.study.size - 1, outside, text)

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
        """The selection's view if a callback composed one; who may replay, and the outcome line
        (this browser's note, else the last replay of anyone)."""
        self.dirty = False
        with self._view_lock:
            view, self._view = self._view, None
        if view is not None:
            self._show(view)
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

    def _show(self, view: StudyView) -> None:
        if tuple(self.study.options) != view.studies:
            self.study.options = view.studies
        if self.study.value != view.study:
            self.study.value = view.study  # type: ignore[misc]  # viser 1.1.1 types value read-only; assigning it is its API
        if view.gains is not None and tuple(self.gain.options) != view.gains:
            self.gain.options = view.gains
        if view.patient_max is not None and self.patient.max != view.patient_max:
            self.patient.max = view.patient_max
        if view.patient_reset and self.patient.value != 0:
            self.patient.value = 0  # type: ignore[misc]  # viser 1.1.1 types value read-only; assigning it is its API
        if self.figures.content != view.figures:
            self.figures.content = view.figures
