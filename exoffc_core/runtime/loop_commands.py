"""What each command does to the loop, applied at a tick boundary (one reason to change: the command set).

``ControlLoop.submit`` calls ``prepare`` in the submitting thread (work too slow for a tick);
the loop calls ``apply`` on its own thread at the start of the next tick, which runs ``execute``:
raising there refuses the command with the exception's message as the reason.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import check_sampled
from exoffc_core.control.progression import Progression, ProgressionSettings
from exoffc_core.errors import ExoffcError, InvalidParameter
from exoffc_core.plant import Plant
from exoffc_core.runtime import catch_loop, progression_loop
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.catch_cycles import CatchCycles, CatchSettings
from exoffc_core.runtime.joint_velocity import JointVelocity
from exoffc_core.runtime.metrics import CycleTracker
from exoffc_core.runtime.pending import PendingCommand
from exoffc_core.runtime.recording import Recorder
from exoffc_core.runtime.state_freshness import StateFreshness
from exoffc_core.safety.supervise import SafetyLimits
from exoffc_core.safety.supervisor import LoopSupervisor
from exoffc_core.sim.patient import PatientModel, SimulatedPatient
from exoffc_core.sim.simulated_leg import patient_plant

log = logging.getLogger(__name__)


class ControlLoop(Protocol):
    """What a command may read and change of the loop (``runtime.loop.ControlLoop`` is the one implementation)."""

    plant: Plant
    controller: AdaptiveFFC
    supervisor: LoopSupervisor
    freshness: StateFreshness
    period: float
    velocity: JointVelocity
    cycles: CycleTracker
    recorder: Recorder | None
    progression: Progression | None
    progression_settings: ProgressionSettings
    catch: CatchCycles | None
    catch_settings: CatchSettings
    clinician_level: float
    rate_hz: float
    ramp_seconds: float
    speed_factor: float
    paused: bool
    fault: str | None
    stop_latched: bool
    true_theta: np.ndarray | None
    tick_count: int

    def settings(self) -> dict: ...

    def safety_time(self) -> float: ...

    def restart_phase_unwrap(self) -> None: ...

    def log_event(self, kind: str, sender: str, detail: dict | str) -> None: ...


def prepare(loop: ControlLoop, command: C.Command) -> PendingCommand:
    """A submitted command with the slow part of its work done (a patient's desired gait built, a
    recording's files opened); resolved at once, refused, if that work fails for a patient."""
    pending = PendingCommand(command)
    if not isinstance(command, C.Command):
        pending.resolve(C.CommandResult(False, f"not a command: {type(command).__name__}"))
        return pending
    try:
        patient = command.patient if isinstance(command, (C.SetPatient, C.LoadSettings)) else None
        if patient is not None and loop.plant.capabilities.simulated_patient:
            pending.prepared = patient_plant(loop.plant).prepare_patient(patient)
        elif isinstance(command, C.StartRecording):
            pending.prepared = Recorder(Path(command.directory), command.name, loop.settings()).start()
    except Exception as exc:
        pending.prepared = f"{type(exc).__name__}: {exc}"
        if isinstance(command, (C.SetPatient, C.LoadSettings)):
            pending.resolve(C.CommandResult(False, str(exc)))
    return pending


def apply(loop: ControlLoop, pending: PendingCommand) -> C.CommandResult:
    """Apply a queued command whole, or refuse it whole with the reason; logged either way.

    Hardware takes only the commands ``commands.applies_to_hardware`` allows. A command that fails
    in an unexpected way is refused, never allowed to end the loop.
    """
    cmd = pending.command
    ok, reason = (True, "") if loop.plant.capabilities.simulated_patient else C.applies_to_hardware(cmd)
    if ok:
        try:
            # Judged again here, whatever its way in: a command that came by pickle (the loop process's pipe) or
            # was edited after it was built skipped its constructor's checks (a NaN level, an absurd pose).
            dataclasses.replace(cmd)
            execute(loop, cmd, pending.prepared)
        except (ExoffcError, ValueError) as exc:
            ok, reason = False, str(exc)
        except Exception as exc:
            log.exception("command %s failed", type(cmd).__name__)
            ok, reason = False, f"{type(cmd).__name__} failed: {type(exc).__name__}: {exc}"
    try:
        loop.log_event(type(cmd).__name__, cmd.sender, {"accepted": ok, "reason": reason, "command": describe(cmd)})
    except Exception:
        log.exception("could not log a command")
    return C.CommandResult(ok, reason, loop.tick_count if ok else -1)


def execute(loop: ControlLoop, cmd: C.Command, prepared: object = None) -> None:
    """Apply one command to the loop's state at a tick boundary (raises to refuse it, with the reason)."""
    ctrl = loop.controller
    if isinstance(cmd, C.SetGains):
        check_sampled(cmd.gains, loop.rate_hz)
        ctrl.ramp_gains(cmd.gains, loop.ramp_seconds)
    elif isinstance(cmd, C.SetTunnelWidth):
        gains = ctrl.gains.replace(tunnel_half_width=cmd.half_width)
        check_sampled(gains, loop.rate_hz)
        ctrl.ramp_gains(gains, loop.ramp_seconds)
    elif isinstance(cmd, C.SetAssistance):
        _field_level_by_hand(loop, cmd.level)
    elif isinstance(cmd, (C.StartProgression, C.SetProgressionSettings, C.StopProgression, C.PauseProgression)):
        retunes = isinstance(cmd, C.SetProgressionSettings) and loop.progression is not None
        if (isinstance(cmd, C.StartProgression) or retunes) and loop.catch is not None:
            # It starts (or, retuned, may ramp) from the level in force: a catch's low level must not be taken for it.
            reason = progression_loop.refusal(loop, cmd)
            if reason is not None:
                raise InvalidParameter(reason)  # refused whole: the catch under way goes on
            catch_loop.end(loop, type(cmd).__name__)
        progression_loop.execute(loop, cmd)
    elif isinstance(cmd, (C.StartCatchCycles, C.SetCatchSettings, C.StopCatchCycles)):
        catch_loop.execute(loop, cmd)
    elif isinstance(cmd, C.SetCompensation):
        ctrl.ramp_compensation(cmd.level, loop.ramp_seconds)
    elif isinstance(cmd, C.Stop):
        loop.stop_latched = True
        if loop.fault is None:
            loop.fault = f"STOP pressed by {cmd.sender}"
        loop.supervisor.request_stop()
        loop.supervisor.disarm()
    elif isinstance(cmd, C.Arm):
        _arm(loop)
    elif isinstance(cmd, C.Disarm):
        loop.supervisor.disarm()
    elif isinstance(cmd, C.SetSafetyLimits):
        _set_safety_limits(loop, cmd.limits)
    elif isinstance(cmd, C.Pause):
        loop.paused = True
    elif isinstance(cmd, C.Resume):
        loop.paused = False
    elif isinstance(cmd, C.ResetPose):
        lim = loop.supervisor.limits
        if not all(lo <= x <= hi for x, lo, hi in zip(cmd.q, lim.q_min, lim.q_max)):
            raise InvalidParameter(
                f"q = ({math.degrees(cmd.q[0]):.4g}, {math.degrees(cmd.q[1]):.4g}) deg lies outside the safety range "
                f"hip {math.degrees(lim.q_min[0]):.0f}..{math.degrees(lim.q_max[0]):.0f} deg, knee "
                f"{math.degrees(lim.q_min[1]):.0f}..{math.degrees(lim.q_max[1]):.0f} deg"
            )
        loop.plant.reset(np.asarray(cmd.q))
        loop.velocity.reset(loop.plant.read().q)
        _restart_phase(loop)
    elif isinstance(cmd, C.ResetAdaptation):
        ctrl.reset_adaptation(None if cmd.a_hat is None else np.asarray(cmd.a_hat))
    elif isinstance(cmd, C.FreezeAdaptation):
        ctrl.freeze()
    elif isinstance(cmd, C.UnfreezeAdaptation):
        ctrl.unfreeze()
    elif isinstance(cmd, C.SetMode):
        ctrl.set_mode(cmd.mode, loop.true_theta)
    elif isinstance(cmd, C.Push):
        patient_plant(loop.plant).push(cmd.force, cmd.direction, cmd.duration)
    elif isinstance(cmd, C.LoadSettings):
        _load_settings(loop, cmd, prepared)
    elif isinstance(cmd, C.SetPatient):
        _replace_patient(loop, cmd.patient, prepared if isinstance(prepared, SimulatedPatient) else None)
    elif isinstance(cmd, C.SetSpeedFactor):
        loop.speed_factor = cmd.factor
    elif isinstance(cmd, C.ResetFault):
        _reset_fault(loop)
    elif isinstance(cmd, C.StartRecording):
        if loop.recorder is not None and loop.recorder.running:
            if isinstance(prepared, Recorder):
                threading.Thread(target=prepared.stop).start()
            raise InvalidParameter("a recording is already running; stop it first")
        if not isinstance(prepared, Recorder):
            raise InvalidParameter(f"could not open the recording: {prepared}")
        loop.recorder = prepared
    elif isinstance(cmd, C.Note):
        pass  # logged, as every command is (``apply``): a note changes nothing else
    elif isinstance(cmd, C.StopRecording):
        if loop.recorder is None:
            raise InvalidParameter("no recording is running")
        loop.log_event("StopRecording", cmd.sender, {"accepted": True})
        rec, loop.recorder = loop.recorder, None
        # Flushing the rest of the rows takes a while: never on the loop's own time.
        threading.Thread(target=rec.stop, name="exoffc-recording-stop", daemon=False).start()
    else:
        raise InvalidParameter(f"unknown command {type(cmd).__name__}")


def _replace_patient(loop: ControlLoop, patient: PatientModel, prepared: SimulatedPatient | None) -> None:
    """The simulated patient swapped in; the known-model mode follows its true parameters."""
    patient_plant(loop.plant).set_patient(patient, prepared)
    loop.true_theta = loop.plant.true_parameters()
    if loop.controller.mode == "known":
        loop.controller.set_mode("known", loop.true_theta)


def _load_settings(loop: ControlLoop, cmd: C.LoadSettings, prepared: object) -> None:
    """Everything is checked before anything changes, so a refused load leaves the loop as it was."""
    ctrl = loop.controller
    check_sampled(cmd.gains, loop.rate_hz)
    if cmd.patient is not None and not isinstance(prepared, SimulatedPatient):
        raise InvalidParameter(f"could not prepare the patient: {prepared}")
    if cmd.patient is not None:
        patient_plant(loop.plant)  # refuses hardware before anything changes
    schedules: list[tuple[Any, C.Command]] = []
    if cmd.progression is not None:
        schedules.append((progression_loop, C.SetProgressionSettings(cmd.progression)))
    if cmd.catch_cycles is not None:
        schedules.append((catch_loop, C.SetCatchSettings(cmd.catch_cycles)))
    for module, settings in schedules:
        reason = module.refusal(loop, settings)
        if reason is not None:
            raise InvalidParameter(f"the preset's settings: {reason}")
    ctrl.ramp_gains(cmd.gains, loop.ramp_seconds)  # the last that may refuse: nothing has changed before it
    for module, settings in schedules:
        module.execute(loop, settings)
    _field_level_by_hand(loop, cmd.assistance)
    ctrl.ramp_compensation(cmd.compensation, loop.ramp_seconds)
    if cmd.patient is not None and isinstance(prepared, SimulatedPatient):
        _replace_patient(loop, cmd.patient, prepared)
    if cmd.a_hat is not None:
        ctrl.reset_adaptation(np.asarray(cmd.a_hat))


def _field_level_by_hand(loop: ControlLoop, level: float) -> None:
    """The holder set the field's level: it ramps there, a catch under way ends, a progression goes on from it."""
    catch_loop.set_by_hand(loop)
    loop.controller.ramp_assistance(level, loop.ramp_seconds)
    progression_loop.set_by_hand(loop, level)


def arm_block(loop: ControlLoop) -> str:
    """Why ``Arm`` would be refused now ("" when it would be taken)."""
    if loop.fault is not None:
        return f"cannot arm while a fault holds ({loop.fault}): reset it first"
    plant = loop.plant
    if not plant.capabilities.device:
        return ""
    state = plant.read()  # takes in what has arrived: the freshest state there is
    now = loop.safety_time()
    if loop.freshness.stale(now, loop.supervisor.limits.watchdog_timeout(loop.period)):
        return "cannot arm: no valid state from the device within the watchdog time (is it on, is the link up?)"
    if state.device_stop:
        return "cannot arm: the device's stop is active (release it, then Reset fault)"
    if state.device_fault:
        bits = (plant.link_status() or {}).get("fault_bits", [])
        return f"cannot arm: the device reports faults ({', '.join(bits)})"
    if not plant.calibrated:
        return "cannot arm: the device's encoders are not referenced (STATUS_CALIBRATED low)"
    lim = loop.supervisor.limits
    q = np.asarray(state.q, dtype=float)
    outside = [
        f"{name} {math.degrees(q[j]):.1f}° not in [{math.degrees(lim.q_min[j]):.1f}, {math.degrees(lim.q_max[j]):.1f}]°"
        for j, name in enumerate(("hip", "knee"))
        if not lim.q_min[j] <= q[j] <= lim.q_max[j]
    ]
    if outside:
        return f"cannot arm outside the safety range ({'; '.join(outside)}): move the leg inside it first"
    mismatch = plant.check_limits(lim.q_min, lim.q_max, lim.torque_limit)
    if mismatch:
        return f"cannot arm: the safety limits exceed the device's: {mismatch}"
    return ""


def _arm(loop: ControlLoop) -> None:
    """Arm (the torque ramps in over ``safety.ARM_RAMP_S``); raises ``InvalidParameter`` with the reason if refused."""
    block = arm_block(loop)
    if block:
        raise InvalidParameter(block)
    if not loop.supervisor.armed:
        tr = loop.supervisor.arm(loop.safety_time())
        if not tr.accepted:
            raise InvalidParameter(tr.reason)
        # The leg moved while disarmed: the law's first armed tick takes the phase from the global projection of
        # the foot, not from the σ tracked before (stale by then), and the cycle in progress is broken.
        _restart_phase(loop)
    loop.plant.enable = True


def _restart_phase(loop: ControlLoop) -> None:
    """The next law tick projects the foot globally; the unwrapped σ and the cycle in progress start afresh."""
    loop.controller.reset_phase()
    loop.restart_phase_unwrap()
    loop.cycles.reset(keep_completed=True)


def _reset_fault(loop: ControlLoop) -> None:
    """Clear latched faults and STOP; stays disarmed (no automatic restart)."""
    loop.fault = None
    loop.stop_latched = False
    loop.supervisor.reset()
    loop.plant.stop = False
    loop.plant.enable = False
    loop.plant.rebaseline()


def _set_safety_limits(loop: ControlLoop, limits: SafetyLimits) -> None:
    """New limits (lowering at once; raising needs disarmed; on hardware, inside the device's)."""
    mismatch = loop.plant.check_limits(limits.q_min, limits.q_max, limits.torque_limit)
    if mismatch:
        raise InvalidParameter(f"these limits exceed the device's: {mismatch}")
    change = loop.supervisor.set_limits(limits)
    if not change.accepted:
        raise InvalidParameter(change.reason)


def describe(cmd: C.Command) -> dict:
    """A command's fields for the event log (JSON-friendly)."""
    out = {}
    for f in dataclasses.fields(cmd):
        v = getattr(cmd, f.name)
        out[f.name] = v.model_dump(mode="json") if hasattr(v, "model_dump") else v
    return out
