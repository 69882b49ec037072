"""One browser's controls (``client.gui``): built per client, so a refused edit never reaches anyone else.

viser applies and broadcasts an edit of a shared ``server.gui`` input before any callback could
refuse it; per-client handles avoid that. A viewer's inputs are disabled; STOP works for all.
Callbacks validate through ``Session`` and report their own errors as notifications.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import viser

from exoffc_app.logic.goal_state import GOAL_INPUTS, GOAL_LABELS, GoalState
from exoffc_app.logic.session import Outcome, Session
from exoffc_app.logic.settings import BY_KEY, SETTINGS, cadence_top
from exoffc_app.views.assistance_plot import AssistancePlot
from exoffc_app.views.exoskeleton import ACTUATOR_LEGEND
from exoffc_app.views.geometry import ARROW_LEGEND
from exoffc_app.views.progression_text import catch_markdown, progression_markdown
from exoffc_app.views.status_text import (
    PathTiming,
    arm_note,
    fault_banner_html,
    fault_is_latched,
    timing_text,
)
from exoffc_core.model.reference_demand import ReferenceTorques
from exoffc_core.runtime.status import LoopStatus

log = logging.getLogger(__name__)

FOLDERS = ("Session", "Assistance", "Adaptation", "Patient", "Progression")
ESTIMATES_NOTE = (
    "â is a compensation learned for this gait, **not an identified model** of the leg: it is not "
    "expected to converge to the true values."
)
SIMULATED_ONLY_ACTIONS = ("reset_pose", "push")
"""Buttons that act on the simulated leg only (disabled on hardware)."""


class ClientPanel:
    """The GUI of one connected browser."""

    def __init__(self, client: viser.ClientHandle, session: Session,
                 path_timing: Callable[[], PathTiming] = PathTiming,
                 goal: GoalState | None = None, patient_url: str | None = None,
                 reference_demand: Callable[[], ReferenceTorques | None] = lambda: None) -> None:  # fmt: skip
        # ``path_timing``: the loop's path's speed profile range and highest cadence now (``views.status_text``).
        # ``goal``: the session goal (its inputs in the Session tab).
        # ``reference_demand``: the loop's path's reference torques for a nominal leg (what a cadence asks).
        self.client, self.session, self.id = client, session, client.client_id
        self.path_timing = path_timing
        self.reference_demand = reference_demand
        self.goal = goal if goal is not None else GoalState(session)
        self.synced_revision = (-1, -1)
        gui = client.gui
        self.stop = gui.add_button("STOP", color="red", icon=viser.Icon.HAND_STOP,
                                   hint="Zero torque now, latched (every browser can press it)")  # fmt: skip
        self.stop.on_click(lambda e: self._stop(e))
        self.glance = gui.add_html("")
        """The session at a glance (``views.glance``), right under STOP."""
        self.buttons: list[viser.GuiButtonHandle] = []
        self.sim_buttons: list[viser.GuiButtonHandle] = []
        # Beside STOP: the latched fault and the safety buttons, whatever tab is open.
        self.fault = gui.add_html("", visible=False)
        self.reset_fault = self._button("Reset fault", "reset_fault", viser.Icon.RESTORE, color="orange")
        self.arm = self._button("Arm", "arm", viser.Icon.POWER, color="green")
        self.disarm = self._button("Disarm", "disarm", viser.Icon.PLAYER_STOP, color="yellow")
        self.arm_note = gui.add_markdown("")
        self.banner = gui.add_markdown("")
        gui.add_markdown(f"{ARROW_LEGEND}\n\n{ACTUATOR_LEGEND}")
        self.role = gui.add_markdown("")
        self.take = gui.add_button("Take control", icon=viser.Icon.LOCK_OPEN)
        self.take.on_click(lambda e: self._report(session.take_control(self.id), "Take control", ok_note=True))
        self.release = gui.add_button("Release control", icon=viser.Icon.LOCK)
        self.release.on_click(lambda e: self._report(session.release(self.id), "Release control", ok_note=True))
        tabs = gui.add_tab_group()
        names = (*FOLDERS, "Plots", "Metrics", "Presets", "Hardware", "Studies")
        self.tabs = {name: tabs.add_tab(name) for name in names}
        self.inputs: dict[str, viser.GuiInputHandle] = {}
        self.goal_inputs: dict[str, viser.GuiInputHandle] = {}
        with self.tabs["Session"]:
            for label, action, icon in (
                ("Start", "start", viser.Icon.PLAYER_PLAY), ("Pause", "pause", viser.Icon.PLAYER_PAUSE),
                ("Reset pose", "reset_pose", viser.Icon.REFRESH),
            ):  # fmt: skip
                self._button(label, action, icon)
        self._build_inputs("Session")
        self._build_goal_inputs()
        with self.tabs["Session"]:
            gui.add_markdown(
                f"**Patient's screen**: open [{patient_url}]({patient_url}) on the display in front of the patient "
                "(read-only: the deviation, the steps and the goal, large)" if patient_url else
                "No patient's screen is served (`exoffc serve --patient-port`)."
            )  # fmt: skip
        with self.tabs["Assistance"]:
            self.free_speed = gui.add_markdown("")
        self._build_inputs("Assistance")
        self._build_inputs("Adaptation")
        with self.tabs["Adaptation"]:
            self._button("Reset adaptation", "reset_adaptation", viser.Icon.REFRESH)
            gui.add_markdown(ESTIMATES_NOTE)
            self.estimates = gui.add_markdown("")
        self._build_inputs("Patient")
        with self.tabs["Patient"]:
            self.push_direction = gui.add_number("Push direction [deg] (0 up, 90 forward)", 90.0, step=5.0)
            self.push_size = gui.add_number("Push size [N]", 40.0, step=5.0)
            self.push_duration = gui.add_number("Push duration [s]", 0.2, step=0.05)
            push = gui.add_button("Push", icon=viser.Icon.ARROW_RIGHT)
            push.on_click(lambda e: self._push(e))
            self.buttons.append(push)
            self.sim_buttons.append(push)
        with self.tabs["Progression"]:
            self.progression_text = gui.add_markdown(progression_markdown(session.status))
            self.assistance_plot = AssistancePlot(gui)
        self._build_inputs("Progression")
        with self.tabs["Progression"]:
            self.catch_text = gui.add_markdown(catch_markdown(session.status, []))
        self.dirty = False
        """Set by a callback: the next frame shows the session's values again, whatever the revision."""
        self.sync(force=True)

    # -- building ------------------------------------------------------------------------------
    def _button(self, label: str, action: str, icon, color: str | None = None) -> viser.GuiButtonHandle:
        b = self.client.gui.add_button(label, icon=icon, color=color)  # type: ignore[arg-type]  # viser types color as a fixed set of names; ours are among them
        b.on_click(lambda e: self._act(e, action, label))
        self.buttons.append(b)
        if action in SIMULATED_ONLY_ACTIONS:
            self.sim_buttons.append(b)
        return b

    def _build_inputs(self, folder: str) -> None:
        gui = self.client.gui
        with self.tabs[folder]:
            container = (
                gui.add_folder("Per-parameter factors of P", expand_by_default=False)
                if folder == "Adaptation"
                else None
            )
            for s in SETTINGS:
                if s.folder != folder:
                    continue  # simulated-only settings are built too, and disabled on hardware (the source can change)
                value = self.session.display(s.key)
                hint = s.hint or None
                h: viser.GuiInputHandle[Any]
                if container is not None and s.key.startswith("P_factor_"):
                    with container:
                        h = gui.add_number(s.label, float(value), step=0.1, hint=hint)
                elif s.kind == "slider":
                    lo, hi, step = s.bounds  # type: ignore[misc]  # a slider setting always has bounds
                    h = gui.add_slider(s.label, lo, hi, step, float(value), hint=hint)
                elif s.kind == "dropdown":
                    h = gui.add_dropdown(s.label, s.options, initial_value=value, hint=hint)
                elif s.kind == "checkbox":
                    h = gui.add_checkbox(s.label, bool(value), hint=hint)
                else:
                    h = gui.add_number(s.label, float(value), step=_step(float(value)), hint=hint)
                h.on_update(self._on_edit(s.key))
                self.inputs[s.key] = h

    def _build_goal_inputs(self) -> None:
        gui = self.client.gui
        with self.tabs["Session"]:
            for g in GOAL_INPUTS:
                value = self.goal.display(g.key)
                if g.key == "goal_kind":
                    h: viser.GuiInputHandle[Any] = gui.add_dropdown(
                        g.label, tuple(GOAL_LABELS.values()), initial_value=value,
                        hint="what the at-a-glance panel and the patient's screen count toward (saved with the preset)",
                    )  # fmt: skip
                else:
                    h = gui.add_number(g.label, float(value), step=1.0 if g.field == "steps" else 0.5)
                h.on_update(self._on_goal_edit(g.key))
                self.goal_inputs[g.key] = h

    # -- callbacks (on viser's thread pool) ----------------------------------------------------
    def _on_goal_edit(self, key: str):
        def callback(event) -> None:
            if event.client is None:
                return  # set from Python (a resync)
            outcome = self.goal.edit(self.id, key, event.target.value)
            if not outcome.ok:
                self._notify("Refused", outcome.message)
            self.dirty = True

        return callback

    def _on_edit(self, key: str):
        def callback(event) -> None:
            if event.client is None:
                return  # set from Python (a resync), not by this browser
            outcome = self.session.edit(self.id, key, event.target.value)
            if not outcome.ok:
                self._notify("Refused", outcome.message)
            self.dirty = True  # the frame thread shows the loop's value again (the refused one is not kept)

        return callback

    def _act(self, event, action: str, label: str) -> None:
        self._report(self.session.act(self.id, action), label)

    def _push(self, event) -> None:
        kw = {
            "force": self.push_size.value,
            "direction_deg": self.push_direction.value,
            "duration": self.push_duration.value,
        }
        self._report(self.session.act(self.id, "push", **kw), "Push")

    def _stop(self, event) -> None:
        self._report(self.session.stop(self.id), "STOP")

    def _report(self, outcome: Outcome, what: str, ok_note: bool = False) -> None:
        if not outcome.ok:
            self._notify(f"{what} refused", outcome.message)
        elif ok_note and outcome.message:
            self.client.add_notification(what, outcome.message, auto_close_seconds=3.0)
        self.dirty = True

    def _notify(self, title: str, body: str) -> None:
        self.client.add_notification(title, body, auto_close_seconds=8.0, color="red")

    # -- from the frame loop -------------------------------------------------------------------
    def sync(self, force: bool = False) -> None:
        """Show the session's values and this browser's role (when they may have changed or a callback marked it).

        Only the frame thread calls it: callbacks never write handles, they set ``dirty``.
        """
        s = self.session
        force, self.dirty = force or self.dirty, False
        revision = (s.revision, self.goal.revision)
        if not force and self.synced_revision == revision:
            return
        self.synced_revision = revision
        holds = s.can_edit(self.id)
        status = s.status
        hardware = status.on_hardware
        for key, h in self.inputs.items():
            value = s.display(key)
            if h.value != value:
                h.value = value  # type: ignore[misc]  # viser 1.1.1 types value read-only; assigning it is its API
            h.disabled = not holds or (hardware and BY_KEY[key].simulated_only)
        for key, h in self.goal_inputs.items():
            value = self.goal.display(key)
            if h.value != value:
                h.value = value  # type: ignore[misc]  # viser 1.1.1 types value read-only; assigning it is its API
            h.disabled = not holds
        for b in self.buttons:
            b.disabled = not holds or (hardware and b in self.sim_buttons)
        self._sync_safety(status)
        self.take.visible = not holds
        self.release.visible = holds
        holder = "nobody" if s.holder is None else ("you" if holds else f"browser {s.holder}")
        self.role.content = (
            "**You hold control.**"
            if holds
            else f"**Read-only**: control is held by {holder}. STOP works for everyone."
        )
        gains = s.status.gains
        timing = self.path_timing()
        cadence = self.inputs["cadence"]
        top = cadence_top(timing.highest_cadence)
        if cadence.max != top:  # type: ignore[attr-defined]  # a slider's handle carries its bounds
            cadence.max = top  # type: ignore[attr-defined]
        demand = self.reference_demand() if gains.cadence is not None else None
        self.free_speed.content = timing_text(gains, timing, demand, s.status.safety.limits.torque_limit)

    def _sync_safety(self, status: LoopStatus) -> None:
        """The fault banner, Reset fault while a fault holds, Arm or Disarm (whichever applies)."""
        latched, armed = fault_is_latched(status), status.armed
        fault = fault_banner_html(status)
        if self.fault.content != fault:
            self.fault.content = fault
        self.fault.visible = bool(fault)
        self.reset_fault.visible = latched
        self.arm.visible = not armed
        self.disarm.visible = armed
        note = arm_note(status)
        if self.arm_note.content != note:
            self.arm_note.content = note

    def show(self, banner: str, estimates: str, glance: str | None = None) -> None:
        """Per-frame text: the status banner, the estimates table and the at-a-glance panel (``glance_html``)."""
        if glance is not None and self.glance.content != glance:
            self.glance.content = glance
        if self.banner.content != banner:
            self.banner.content = banner
        if self.estimates.content != estimates:
            self.estimates.content = estimates

    def show_cycles(self, cycles: list) -> None:
        """The Progression tab (1 Hz): its texts and the assistance trajectory of the session's cycles."""
        status = self.session.status
        for handle, text in ((self.progression_text, progression_markdown(status)),
                             (self.catch_text, catch_markdown(status, cycles))):  # fmt: skip
            if handle.content != text:
                handle.content = text
        self.assistance_plot.show(cycles)


def _step(value: float) -> float:
    """A number box's step: about 1 % of the value, a power of ten."""
    if value == 0 or not math.isfinite(value):
        return 0.1
    return 10.0 ** math.floor(math.log10(abs(value)) - 1)
