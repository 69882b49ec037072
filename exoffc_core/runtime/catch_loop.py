"""Catch cycles in the control loop: their commands, their ramps after each cycle, the abort on |d|, their end.

The schedule is ``runtime.catch_cycles``; here is how the loop drives it. Each ramp it asks for goes to the
controller (``ramp_assistance``) and to the event log with its reason; the cycle that runs at the catch level
carries ``FLAG_CATCH`` in its telemetry rows, from which the cycle metrics mark it. A level set by hand, a fault
or StopCatchCycles ends a catch under way: by hand the holder's level applies, otherwise the level ramps (or,
disarmed, jumps) back to the one in force before it.
"""

from __future__ import annotations

from typing import Protocol

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.errors import InvalidParameter
from exoffc_core.plant import Plant
from exoffc_core.runtime import commands as C
from exoffc_core.runtime import hardware_consent
from exoffc_core.runtime.catch_cycles import ABORT_RAMP_S, CatchCycles, CatchSettings, LevelChange
from exoffc_core.runtime.metrics import CycleMetrics, CycleTracker

WHAT = "catch cycles"


class CatchingLoop(Protocol):
    """What catch cycles read and change of the loop (``runtime.loop.ControlLoop``)."""

    plant: Plant
    controller: AdaptiveFFC
    cycles: CycleTracker
    catch: CatchCycles | None
    catch_settings: CatchSettings

    def log_event(self, kind: str, sender: str, detail: dict | str) -> None: ...


def refusal(loop: CatchingLoop, cmd: C.Command) -> str | None:
    """Why ``execute`` would refuse ``cmd`` (None: it would take it); checked before anything changes."""
    running = loop.catch is not None
    if isinstance(cmd, C.StartCatchCycles):
        settings = cmd.settings if cmd.settings is not None else loop.catch_settings
        return hardware_consent.refusal(loop.plant.capabilities, WHAT, settings, starting=True, running=running)
    if isinstance(cmd, C.SetCatchSettings):
        return hardware_consent.refusal(loop.plant.capabilities, WHAT, cmd.settings, starting=False, running=running)
    return None


def execute(loop: CatchingLoop, cmd: C.Command) -> None:
    """Apply a catch-cycle command (raises to refuse it, with the reason: ``refusal``)."""
    reason = refusal(loop, cmd)
    if reason is not None:
        raise InvalidParameter(reason)
    if isinstance(cmd, C.StartCatchCycles):
        end(loop, "catch cycles started again")  # a catch under way first returns to the level it began from
        settings = cmd.settings if cmd.settings is not None else loop.catch_settings
        loop.catch_settings = settings
        loop.catch = CatchCycles(settings, base_level=loop.controller.assistance_target)
    elif isinstance(cmd, C.SetCatchSettings):
        loop.catch_settings = cmd.settings
        if loop.catch is not None:
            loop.catch.settings = cmd.settings
    elif isinstance(cmd, C.StopCatchCycles):
        end(loop, "stopped")
        loop.catch = None


def after_cycle(loop: CatchingLoop, m: CycleMetrics) -> None:
    """A cycle completed (after the progression judged it): the schedule's ramp, if any; a catch cycle marked."""
    if loop.catch is None:
        return
    change, catching = loop.catch.after_cycle(m, loop.controller.assistance_target)
    if catching:  # its rows carry FLAG_CATCH from the next tick: the cycle metrics mark it from them
        loop.log_event("catch", "loop", {"cycle": m.cycle + 1, "level": loop.controller.assistance,
                                         "reason": "catch cycle begins"})  # fmt: skip
    if change is not None:
        _ramp(loop, change, m.cycle)


def during_tick(loop: CatchingLoop, d: float) -> None:
    """A tick's d [m] while a catch ramps down or runs: past the bound, the catch is aborted."""
    if loop.catch is None or not loop.catch.watching:
        return
    change = loop.catch.during_tick(d)
    if change is not None:
        _ramp(loop, change, -1)


def scores(loop: CatchingLoop) -> bool:
    """Whether the cycle now ending counts for the progression (no catch cycles, or an ordinary cycle)."""
    return loop.catch is None or loop.catch.scores()


def set_by_hand(loop: CatchingLoop) -> None:
    """The holder set the field's level: a catch under way ends there (their ramp replaces it)."""
    if loop.catch is not None and loop.catch.active:
        loop.catch.end()
        loop.log_event("catch", "loop", {"reason": "ended: the field level was set by hand"})


def on_fault(loop: CatchingLoop) -> None:
    """A fault latched: a catch under way ends, the level back where it was (disarmed now: no torque to ramp)."""
    back = None if loop.catch is None else loop.catch.end()
    if back is not None:
        loop.controller.assistance = back
        loop.log_event("catch", "loop", {"level": back, "reason": "ended: fault"})


def end(loop: CatchingLoop, why: str) -> None:
    """End a catch under way, ramping back to the level it began from."""
    back = None if loop.catch is None else loop.catch.end()
    if back is not None:
        _ramp(loop, LevelChange(back, ABORT_RAMP_S, f"ended: {why}"), -1)


def _ramp(loop: CatchingLoop, change: LevelChange, cycle: int) -> None:
    loop.controller.ramp_assistance(change.level, change.seconds)
    loop.log_event("catch", "loop", change.event(cycle))
