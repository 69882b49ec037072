"""One browser's Presets tab: pick, load, save, save as, delete (confirmed), revert; what differs; the history."""

from __future__ import annotations

import logging
from collections.abc import Callable

import viser

from exoffc_app.logic.preset_session import PresetSession
from exoffc_app.logic.session import Outcome
from exoffc_app.views.progress_text import progress_markdown
from exoffc_core.conventions import LEG_SIDES

log = logging.getLogger(__name__)


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    text = str(v)
    return text if len(text) <= 40 else text[:37] + "…"


class PresetPanel:
    """The Presets tab of one browser (built inside that tab)."""

    def __init__(self, client: viser.ClientHandle, presets: PresetSession,
                 sessions: Callable[[str], list[dict]] = lambda name: []) -> None:  # fmt: skip
        self.client, self.presets, self.id = client, presets, client.client_id
        self.sessions_of = sessions
        self._shown_sessions: object = None
        gui = client.gui
        self.synced = -1
        names = tuple(presets.store.names()) or (presets.name,)
        self.choice = gui.add_dropdown(
            "Patient preset", names, initial_value=presets.name if presets.name in names else names[0]
        )
        self.load = gui.add_button("Load preset", icon=viser.Icon.UPLOAD)
        self.anyway = gui.add_checkbox("Use its learned â even if learned on another leg or path", False,
                                       hint="offered with a warning; "
                                            "it must still lie inside the adaptation box")  # fmt: skip
        self.load.on_click(
            lambda e: self._report(presets.load(self.id, str(self.choice.value), bool(self.anyway.value)), "Load")
        )
        self.leg_side = gui.add_dropdown("Leg the device drives", LEG_SIDES, initial_value=presets.leg_side,
                                         hint="saved with the preset: exports name this side's joints")  # fmt: skip
        self.leg_side.on_update(lambda e: self._set_leg_side(str(self.leg_side.value)))
        self.save = gui.add_button(
            "Save", icon=viser.Icon.DEVICE_FLOPPY, hint="save the live settings and the learned â"
        )
        self.save.on_click(lambda e: self._report(presets.save(self.id), "Save"))
        self.new_name = gui.add_text("New preset name", "")
        self.save_as = gui.add_button("Save as", icon=viser.Icon.COPY)
        self.save_as.on_click(
            lambda e: self._report(presets.save(self.id, str(self.new_name.value).strip(), as_new=True), "Save as")
        )
        self.revert = gui.add_button("Revert to saved", icon=viser.Icon.ARROW_BACK_UP)
        self.revert.on_click(lambda e: self._report(presets.revert(self.id), "Revert"))
        self.delete = gui.add_button("Delete preset…", color="red", icon=viser.Icon.TRASH)
        self.delete.on_click(lambda e: self._confirm_delete())
        self.marker = gui.add_markdown("")
        self.progress = gui.add_markdown("")
        self.history = gui.add_markdown("")
        self.inputs = (self.load, self.anyway, self.leg_side, self.save, self.new_name, self.save_as, self.revert,
                       self.delete)  # fmt: skip
        self.dirty = False
        """Set by a callback: the frame thread refreshes the tab at its next frame."""
        self.refresh(force=True)

    def _confirm_delete(self) -> None:
        name = str(self.choice.value)
        with self.client.gui.add_modal(f"Delete preset {name!r}?") as modal:
            self.client.gui.add_markdown(
                f"This removes **{name}** and its history from `{self.presets.store.directory}`."
            )
            yes = self.client.gui.add_button("Delete", color="red")
            no = self.client.gui.add_button("Cancel")

            @yes.on_click
            def _(e) -> None:
                modal.close()
                self._report(self.presets.delete(self.id, name), "Delete")

            @no.on_click
            def _(e) -> None:
                modal.close()

    def _set_leg_side(self, side: str) -> None:
        # The tab's own sync sets the value too (and runs this): only a change is the user's.
        if side != self.presets.leg_side:
            outcome = self.presets.set_leg_side(self.id, side)
            if not outcome.ok:
                self._report(outcome, "Leg side")
            self.dirty = True

    def _report(self, outcome: Outcome, what: str) -> None:
        if outcome.ok:
            self.client.add_notification(what, outcome.message or "done", auto_close_seconds=4.0)
        else:
            self.client.add_notification(f"{what} refused", outcome.message, auto_close_seconds=8.0, color="red")
        self.dirty = True  # the frame thread refreshes this tab next

    def refresh(self, force: bool = False) -> None:
        """Options, roles, the differences marker and the history (1 Hz, and after an action)."""
        p = self.presets
        force, self.dirty = force or self.dirty, False
        holds = p.session.can_edit(self.id)
        for h in self.inputs:
            h.disabled = not holds
        if force or self.synced != p.revision:
            self.synced = p.revision
            names = tuple(p.store.names()) or (p.name,)
            if tuple(self.choice.options) != names:
                self.choice.options = names
            if self.choice.value != p.name and p.name in names:
                self.choice.value = p.name  # type: ignore[misc]  # viser 1.1.1 types value read-only; assigning it is its API
            if self.leg_side.value != p.leg_side:
                self.leg_side.value = p.leg_side  # type: ignore[misc]  # as above
            try:
                entries = p.store.history(p.name)[-8:]
            except Exception as exc:  # a damaged log must not break the panel
                entries = []
                log.warning("history of %s: %s", p.name, exc)
            lines = [f"**History of {p.name}** (newest first):"]
            for e in reversed(entries):
                changes = ", ".join(f"{c['field']}: {_fmt(c['old'])} → {_fmt(c['new'])}" for c in e["changes"][:4])
                more = f" (+{len(e['changes']) - 4} more)" if len(e["changes"]) > 4 else ""
                lines.append(f"- {e['when'][:19]} {e['who']}: {changes or 'no change'}{more}")
            self.history.content = "\n".join(lines)
        sessions = self.sessions_of(p.name)
        if force or self._shown_sessions != (p.name, sessions):
            self._shown_sessions = (p.name, sessions)
            self.progress.content = progress_markdown(p.name, sessions)
        diffs = p.differences()
        if diffs:
            items = "\n".join(f"- {f}: saved {_fmt(a)}, live {_fmt(b)}" for f, a, b in diffs[:10])
            text = f"● **Live settings differ from the saved preset {p.name!r}**:\n{items}"
        else:
            text = f"✓ Live settings match the saved preset **{p.name}**."
        if self.marker.content != text:
            self.marker.content = text
