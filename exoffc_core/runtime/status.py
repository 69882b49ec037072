"""``LoopStatus``: the loop's non-numeric state, one field per fact, as a frozen model that crosses the process pipe.

What a dashboard shows beside the telemetry: faults and arming, the mode, gains and levels, the
source (simulated leg or hardware) and its patient or link, the supervisor's limits and log, the
path. The loop builds it on request (``ControlLoop.status``); ``ProcessClient.query("status")``
returns the same object from the loop's process. Lengths in metres, named so.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

from exoffc_core.control.gains import FieldGains
from exoffc_core.control.progression import ProgressionSettings, ProgressionStatus
from exoffc_core.runtime.catch_cycles import CatchSettings, CatchStatus
from exoffc_core.safety.supervisor import SafetyStatus
from exoffc_core.sim.patient import PatientModel


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class PathStatus(_Frozen):
    """The desired path the loop tracks."""

    l1_m: float
    """Thigh length the path was built for [m]."""
    l2_m: float
    """Shank length the path was built for [m]."""
    length_m: float
    """Arc length L of the closed path [m]."""
    source: str
    """Where it came from (normative group or file, and its regularization)."""


class LoopStatus(_Frozen):
    """The loop's non-numeric state at one moment."""

    fault: str | None
    """Why the loop holds zero torque (latched until ResetFault), or None."""
    stop_latched: bool
    """A STOP holds until ResetFault."""
    armed: bool
    """Armed and nothing latched: torque may reach the plant."""
    paused: bool
    dead: bool
    """An exception ended the loop; it will not tick again."""
    mode: str
    """The controller's mode (``control.law.CONTROL_MODES``)."""
    frozen: bool
    """Adaptation frozen."""
    gains: FieldGains
    """The gains being ramped to (the target of the last edit)."""
    assistance: float
    """Field assistance level being ramped to, in [0, 1] (during a catch cycle: the level it returns to)."""
    compensation: float
    """Model compensation level being ramped to, in [0, 1]."""
    speed_factor: float
    """Multiple of real time (simulated leg only; 1 on hardware)."""
    recording: bool
    recording_note: str = ""
    """Why the last recording stopped by itself (low disk space, a write error); "" while it runs or none did."""
    source: Literal["simulated", "hardware"]
    """What the loop drives: the simulated leg or a device."""
    patient: PatientModel | None
    """The simulated patient (None on hardware)."""
    cycles_completed: int
    link: dict[str, Any] | None
    """The hardware link's meters and the device's mapping and limits (``HardwareLink.link_status``); None: no link."""
    safety: SafetyStatus
    fault_log: tuple[dict[str, Any], ...]
    """The most recent fault events, oldest first."""
    path: PathStatus
    progression: ProgressionStatus | None = None
    """Progressive assistance while on (None: off)."""
    progression_settings: ProgressionSettings = ProgressionSettings()
    """The settings progressive assistance starts with (the preset's)."""
    catch: CatchStatus | None = None
    """Catch cycles while on (None: off)."""
    catch_settings: CatchSettings = CatchSettings()
    """The settings catch cycles start with (the preset's)."""

    @property
    def on_hardware(self) -> bool:
        return self.source == "hardware"
