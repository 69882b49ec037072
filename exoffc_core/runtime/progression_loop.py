"""Progressive assistance in the control loop: its commands, its step after each cycle, its hold on a fault.

The state machine is ``control.progression``; here is how the loop drives it. A step ramps the field's level
(``ramp_seconds``, as any level change) and goes to the event log with its reason. The holder keeps control: a
field level set by hand (SetAssistance, a preset load) overrides the progression's, which goes on from it;
PauseProgression holds it; StopProgression ends it with the level where it is. After a fault the progression
pauses and the field's level goes back to the clinician's (the last set by hand), so a re-arm starts there, not at
the progression's level; the holder resumes it (PauseProgression False) when they choose. On hardware it runs only
when its settings say ``on_hardware`` (``hardware_consent``).
"""

from __future__ import annotations

from typing import Protocol

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.progression import Progression, ProgressionSettings
from exoffc_core.errors import InvalidParameter
from exoffc_core.plant import Plant
from exoffc_core.runtime import commands as C
from exoffc_core.runtime import hardware_consent
from exoffc_core.runtime.metrics import CycleMetrics

WHAT = "progressive assistance"


class ProgressingLoop(Protocol):
    """What progressive assistance reads and changes of the loop (``runtime.loop.ControlLoop``)."""

    plant: Plant
    controller: AdaptiveFFC
    ramp_seconds: float
    progression: Progression | None
    progression_settings: ProgressionSettings
    clinician_level: float

    def log_event(self, kind: str, sender: str, detail: dict | str) -> None: ...


def refusal(loop: ProgressingLoop, cmd: C.Command) -> str | None:
    """Why ``execute`` would refuse ``cmd`` (None: it would take it); checked before anything changes."""
    running = loop.progression is not None
    if isinstance(cmd, C.StartProgression):
        settings = cmd.settings if cmd.settings is not None else loop.progression_settings
        return hardware_consent.refusal(loop.plant.capabilities, WHAT, settings, starting=True, running=running)
    if isinstance(cmd, C.SetProgressionSettings):
        return hardware_consent.refusal(loop.plant.capabilities, WHAT, cmd.settings, starting=False, running=running)
    if isinstance(cmd, C.PauseProgression) and loop.progression is None:
        return "progressive assistance is not on"
    return None


def execute(loop: ProgressingLoop, cmd: C.Command) -> None:
    """Apply a progression command (raises to refuse it, with the reason: ``refusal``)."""
    reason = refusal(loop, cmd)
    if reason is not None:
        raise InvalidParameter(reason)
    if isinstance(cmd, C.StartProgression):
        settings = cmd.settings if cmd.settings is not None else loop.progression_settings
        loop.progression_settings = settings
        level = loop.controller.assistance_target
        loop.clinician_level = level
        loop.progression = Progression(settings, level)
        if loop.progression.level != level:  # the clinician's level outside [floor, ceiling]: brought inside
            loop.controller.ramp_assistance(loop.progression.level, loop.ramp_seconds)
    elif isinstance(cmd, C.SetProgressionSettings):
        loop.progression_settings = cmd.settings
        if loop.progression is not None:
            loop.progression.retune(cmd.settings)
            if loop.progression.level != loop.controller.assistance_target:  # a new floor or ceiling moved it
                loop.controller.ramp_assistance(loop.progression.level, loop.ramp_seconds)
    elif isinstance(cmd, C.StopProgression):
        loop.progression = None
    elif isinstance(cmd, C.PauseProgression):
        assert loop.progression is not None  # refusal() said so
        loop.progression.paused = bool(cmd.paused)


def set_by_hand(loop: ProgressingLoop, level: float) -> None:
    """The holder set the field's level (SetAssistance, a preset load): the clinician's level, and the
    progression's from here."""
    loop.clinician_level = level
    if loop.progression is not None:
        loop.progression.override(level)


def after_cycle(loop: ProgressingLoop, m: CycleMetrics) -> None:
    """A cycle completed: the progression's step, if any, ramped and logged."""
    if loop.progression is None:
        return
    step = loop.progression.after_cycle(m)
    if step is not None:
        loop.controller.ramp_assistance(step.level, loop.ramp_seconds)
        loop.log_event("progression", "loop", step.event())


def on_fault(loop: ProgressingLoop) -> None:
    """A fault latched: the progression pauses and the field's level returns to the clinician's."""
    if loop.progression is None or loop.progression.paused:
        return
    loop.progression.hold_for_fault(loop.clinician_level)
    loop.controller.assistance = loop.clinician_level  # disarmed now: no torque to ramp
    loop.log_event("progression", "loop", {"paused": True, "level": loop.clinician_level, "reason": "fault"})
