"""What a control loop reports of itself: the status a dashboard shows, the settings a recording keeps."""

from __future__ import annotations

from typing import Protocol

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.progression import Progression, ProgressionSettings
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.plant import Plant
from exoffc_core.runtime.catch_cycles import CatchCycles, CatchSettings
from exoffc_core.runtime.joint_velocity import JointVelocity
from exoffc_core.runtime.metrics import CycleTracker
from exoffc_core.runtime.recording import Recorder
from exoffc_core.runtime.status import LoopStatus, PathStatus
from exoffc_core.safety.supervisor import LoopSupervisor
from exoffc_core.version import code_version


class ReportedLoop(Protocol):
    """What the reports read (``runtime.loop.ControlLoop``)."""

    plant: Plant
    controller: AdaptiveFFC
    supervisor: LoopSupervisor
    cycles: CycleTracker
    recorder: Recorder | None
    progression: Progression | None
    progression_settings: ProgressionSettings
    catch: CatchCycles | None
    catch_settings: CatchSettings
    rate_hz: float
    speed_factor: float
    paused: bool
    dead: bool
    fault: str | None
    stop_latched: bool
    device_link: dict | None
    arm_refusal: str
    velocity: JointVelocity
    path_choice: PathChoice | None

    @property
    def armed(self) -> bool: ...


def loop_status(loop: ReportedLoop) -> LoopStatus:
    """The loop's non-numeric state, one field per fact (the device's part as of its last refresh)."""
    ctrl = loop.controller
    path = ctrl.path
    return LoopStatus(
        fault=loop.fault,
        stop_latched=loop.stop_latched,
        armed=loop.armed,
        paused=loop.paused,
        dead=loop.dead,
        mode=ctrl.mode,
        frozen=ctrl.frozen,
        gains=ctrl.gains,
        # During a catch the level in force is the catch's; the session's level is the one it returns to.
        assistance=loop.catch.base_level if loop.catch is not None and loop.catch.active else ctrl.assistance_target,
        compensation=ctrl.compensation_target,
        speed_factor=loop.speed_factor,
        recording=loop.recorder is not None and loop.recorder.running,
        recording_note="" if loop.recorder is None else loop.recorder.stop_reason,
        source=loop.plant.capabilities.source,
        patient=loop.plant.describe_patient(),
        cycles_completed=len(loop.cycles.completed),
        link=loop.device_link,
        safety=loop.supervisor.status(loop.arm_refusal),
        fault_log=tuple(loop.supervisor.log.recent()),
        path=PathStatus(l1_m=path.l1, l2_m=path.l2, length_m=path.length, source=path.source),
        progression=None if loop.progression is None else loop.progression.status(),
        progression_settings=loop.progression_settings,
        catch=None if loop.catch is None else loop.catch.status(),
        catch_settings=loop.catch_settings,
    )


def loop_settings(loop: ReportedLoop) -> dict:
    """What a recording's sidecar keeps of the session's settings (JSON-friendly)."""
    ctrl = loop.controller
    path = ctrl.path
    out = {
        "rate_hz": loop.rate_hz,
        "gains": ctrl.gains.model_dump(mode="json"),
        "mode": ctrl.mode,
        "assistance": ctrl.assistance,
        "exact_frame": ctrl.exact_frame,
        "safety_limits": loop.supervisor.limits.model_dump(mode="json"),
        "velocity_cutoff_hz": loop.velocity.cutoff_hz,
        "path": {
            "source": path.source,
            "l1_m": path.l1,
            "l2_m": path.l2,
            "length_m": path.length,
            "choice": None if loop.path_choice is None else loop.path_choice.model_dump(mode="json"),
        },
        "plant": loop.plant.capabilities.source,
        "code_version": code_version(),
        "progression_settings": loop.progression_settings.model_dump(mode="json"),
    }
    patient = loop.plant.describe_patient()
    if patient is not None:
        out["patient"] = patient
    return out
