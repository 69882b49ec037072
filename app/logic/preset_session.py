"""Presets in the dashboard: save what the session runs, load a preset into it, show what differs.

Saving belongs to the browser holding control. Loading applies at tick boundaries: gains and both
levels ramp (≥ 1 s) while the leg walks; the learned estimate, the simulated patient, the
lengths, the path and the limits need a pause (a session with another leg or path is rebuilt).
No viser here.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable

import numpy as np

from exoffc_app.logic.goal_state import GoalState
from exoffc_app.logic.session import Outcome, Session
from exoffc_core.control.gains import check_sampled
from exoffc_core.conventions import LEG_SIDES, LegSide
from exoffc_core.errors import ExoffcError
from exoffc_core.presets.apply import learned_now, loop_config, warm_start
from exoffc_core.presets.schema import (
    Preset,
    PresetError,
    differences,
)
from exoffc_core.presets.store import PresetStore
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.process import LoopConfig

log = logging.getLogger(__name__)

IGNORED_IN_DIFF = ("modified", "created", "learned")
"""Not shown as "live settings differ": times, and â (it changes every tick while learning)."""


class PresetSession:
    """The preset side of a dashboard session.

    Args:
        session: The control session (who holds control, the loop client).
        store: Where presets live.
        name: The preset the session was started from.
        preset: That preset as loaded.
        restart: Rebuilds the session from a loop configuration (a different leg, path or limits).
        goal: The session goal the dashboard holds (saved with the preset, set when one loads; None: not kept).
        on_loaded: Told (name, whether it is another preset's) when a preset has loaded.
    """

    def __init__(self, session: Session, store: PresetStore, name: str, preset: Preset,
                 restart: Callable[[LoopConfig], None], goal: GoalState | None = None,
                 on_loaded: Callable[[str, bool], None] | None = None) -> None:  # fmt: skip
        self.session, self.store, self.restart, self.goal = session, store, restart, goal
        self.on_loaded = on_loaded
        self.name, self.saved = name, preset
        self._lock = threading.Lock()
        self.revision = 0
        self._leg_side: LegSide | None = None
        """The leg the device drives as set in the session (None: the saved preset's)."""

    # -- what the session runs now -------------------------------------------------------------
    def live(self) -> Preset:
        """The loaded preset with the session's current gains, levels and learned â."""
        status = self.session.status
        update: dict = {
            "gains": status.gains,
            "assistance": status.assistance,
            "compensation": status.compensation,
            "progression": status.progression_settings,
            "catch_cycles": status.catch_settings,
        }
        if self.goal is not None:
            update["session_goal"] = self.goal.goal
        if self._leg_side is not None:
            update["leg_side"] = self._leg_side
        if status.patient is not None and self.saved.simulated_patient is not None:
            update["simulated_patient"] = status.patient
        return self.saved.model_copy(update=update)

    def differences(self) -> list[tuple[str, object, object]]:
        """(field, saved, live) for the settings that differ from the saved preset."""
        return [d for d in differences(self.saved, self.live()) if not d[0].startswith(IGNORED_IN_DIFF)]

    def _learned(self, preset: Preset):
        t = self.session.client.latest()
        if t is None:
            return preset.learned
        cycles = self.session.client.query("cycles", 0)
        rms = cycles[-1].rms_abs_d if cycles else float("nan")  # type: ignore[index]  # the answer to the cycles query is a list of CycleMetrics
        return learned_now(np.asarray(t.a_hat), preset, t.t, rms)

    @property
    def leg_side(self) -> LegSide:
        """The leg the device drives, as the live preset says (saved with it; the exports' names)."""
        return self._leg_side if self._leg_side is not None else self.saved.leg_side

    # -- actions (holder only) -----------------------------------------------------------------
    def set_leg_side(self, client_id: int, side: str) -> Outcome:
        """Say which leg the device drives (``Preset.leg_side``): part of the live preset until it is saved."""
        if side == self.leg_side:
            return Outcome(True, f"the {side} leg")
        if not self.session.can_edit(client_id):
            return Outcome(False, "read-only: take control to change the leg side")
        if side not in LEG_SIDES:
            return Outcome(False, f"the leg side is one of {', '.join(LEG_SIDES)}, not {side!r}")
        with self._lock:
            self._leg_side = side
            self.revision += 1
        return Outcome(True, f"the {side} leg (save the preset to keep it)")

    def save(self, client_id: int, name: str | None = None, as_new: bool = False) -> Outcome:
        """Save the live settings and the current â as ``name`` (default: the loaded preset)."""
        if not self.session.can_edit(client_id):
            return Outcome(False, "read-only: take control to save")
        target = name or self.name
        with self._lock:
            try:
                live = self.live()
                live = live.model_copy(update={"learned": self._learned(live)})
                written = self.store.save(target, live, who=f"client-{client_id}", must_exist=False if as_new else None,
                                          created_now=as_new)  # fmt: skip
            except (PresetError, ExoffcError, ValueError) as exc:
                return Outcome(False, str(exc))
            self.name, self.saved, self._leg_side = target, written, None
            self.revision += 1
        return Outcome(True, f"saved as {target!r}")

    def delete(self, client_id: int, name: str) -> Outcome:
        if not self.session.can_edit(client_id):
            return Outcome(False, "read-only: take control to delete")
        if name == self.name:
            return Outcome(False, "this preset is loaded: load another before deleting it")
        try:
            self.store.delete(name)
        except PresetError as exc:
            return Outcome(False, str(exc))
        self.revision += 1
        return Outcome(True, f"deleted {name!r}")

    def revert(self, client_id: int) -> Outcome:
        """Back to the saved preset: the live settings return to it (ramping)."""
        return self.load(client_id, self.name)

    def load(self, client_id: int, name: str, use_learned_anyway: bool = False) -> Outcome:
        """Load ``name`` into the session (gains and levels ramp; the rest needs a pause).

        A learned â whose context differs (another leg or path) is offered, not used: the notes say
        why, and ``use_learned_anyway`` uses it all the same. It must lie inside the adaptation
        box in any case.
        """
        if not self.session.can_edit(client_id):
            return Outcome(False, "read-only: take control to load a preset")
        try:
            preset = self.store.load(name)
            check_sampled(preset.gains, self.session.rate_hz)
        except (PresetError, ExoffcError) as exc:
            return Outcome(False, str(exc))
        status = self.session.status
        same_leg = self._same_leg_and_path(preset)
        paused = status.paused
        ws = warm_start(preset)
        a_hat = ws.a_hat
        notes = [f"learned â not used: {p}" for p in ws.problems]
        if use_learned_anyway and a_hat is None and preset.learned is not None:
            outside = preset.learned.within_bounds(preset.gains)
            if outside:
                return Outcome(False, "the learned â lies outside the adaptation box: " + "; ".join(outside))
            a_hat = preset.learned.a_hat
            notes = [f"learned â used although {p}" for p in ws.problems]
        if not same_leg or preset.safety != self.saved.safety:
            if not paused:
                return Outcome(False, "this preset has another leg, path or limits: pause first, then load")
            try:
                config, _ = loop_config(preset, start_paused=True)
                if a_hat is not None:
                    config = dataclasses.replace(config, a_hat0=tuple(a_hat))
            except (PresetError, ExoffcError) as exc:
                return Outcome(False, str(exc))
            try:
                self.restart(config)
            except ExoffcError as exc:
                return Outcome(False, f"the session could not be rebuilt: {exc}")
            sender = f"client-{client_id}"
            levels = C.LoadSettings(preset.gains, preset.assistance, preset.compensation, sender=sender,
                                    progression=preset.progression, catch_cycles=preset.catch_cycles)  # fmt: skip
            result = self.session.client.submit(levels)
            if not result.accepted:
                return Outcome(False, f"the rebuilt session refused the preset's levels: {result.reason}")
            self._loaded(name, preset)
            return Outcome(True, "; ".join(["session rebuilt for this preset (paused: press Start)", *notes]))
        sender = f"client-{client_id}"
        patient, start_from = None, None
        if paused:
            patient, start_from = preset.simulated_patient, (None if a_hat is None else tuple(a_hat))
        elif a_hat is not None or preset.simulated_patient is not None:
            notes.append("the learned â and the patient load on a pause: pause and load again to apply them")
        if patient is not None and self.session.status.on_hardware:
            patient = None  # a preset's simulated patient means nothing to a device
        load = C.LoadSettings(preset.gains, preset.assistance, preset.compensation, patient=patient,
                              a_hat=start_from, progression=preset.progression, catch_cycles=preset.catch_cycles,
                              sender=sender)  # fmt: skip
        result = self.session.client.submit(load)  # one command: the whole preset at one tick, or none of it
        if not result.accepted:
            return Outcome(False, f"the preset was not loaded (nothing changed): {result.reason}")
        self._loaded(name, preset)
        return Outcome(True, "; ".join([f"loaded {name!r} (gains and levels ramp over 1 s)", *notes]))

    def _loaded(self, name: str, preset: Preset) -> None:
        """``preset`` is now the session's: the adaptation gain is shown again as scale 1 of its P."""
        self.session.local.update(
            {"base_P": preset.gains.adaptation.P.tolist(), "P_scale": 1.0, "P_factors": (1.0,) * 8}
        )
        self.session.refresh()
        if self.goal is not None:
            self.goal.set(preset.session_goal)
        self.session.revision += 1
        with self._lock:
            renamed = name != self.name
            self.name, self.saved, self._leg_side = name, preset, None
            self.revision += 1
        if self.on_loaded is not None:
            self.on_loaded(name, renamed)

    def _same_leg_and_path(self, preset: Preset) -> bool:
        p = self.session.status.path
        return (
            abs(p.l1_m - preset.thigh_length) < 1e-9
            and abs(p.l2_m - preset.shank_length) < 1e-9
            and preset.path == self.saved.path
        )
