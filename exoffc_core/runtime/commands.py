"""Commands into the control loop: frozen objects, applied whole at a tick boundary.

Each command says which plants it applies to: ``simulation_only`` commands (reset pose, push,
patient model, speed factor, known-parameter mode) are rejected on hardware with a reason.
A command is validated when built (bad values raise ``InvalidParameter``) and again by the
loop against its current state (``CommandResult.accepted`` False with a ``reason``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from exoffc_core.control.gains import FieldGains
from exoffc_core.control.law import CONTROL_MODES, Mode
from exoffc_core.control.progression import ProgressionSettings
from exoffc_core.errors import InvalidParameter
from exoffc_core.model.leg_model import PARAMETER_LIMIT
from exoffc_core.runtime.catch_cycles import CatchSettings
from exoffc_core.safety.supervise import SafetyLimits
from exoffc_core.sim.patient import PatientModel


def _finite(name: str, value: float, lo: float, hi: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise InvalidParameter(f"{name} must be a finite number in [{lo}, {hi}], got {value!r}")


@dataclasses.dataclass(frozen=True)
class Command:
    """Base of every command. ``sender`` names who sent it (for the event log)."""

    sender: str = dataclasses.field(default="local", kw_only=True)
    simulation_only: ClassVar[bool] = False


@dataclasses.dataclass(frozen=True)
class SetGains(Command):
    """Replace the whole gain set (checked against the loop's rate before it is applied)."""

    gains: FieldGains

    def __post_init__(self) -> None:
        if not isinstance(self.gains, FieldGains):
            raise InvalidParameter(f"gains must be a FieldGains, got {type(self.gains).__name__}")


@dataclasses.dataclass(frozen=True)
class SetTunnelWidth(Command):
    """Tunnel half-width D_t [m]."""

    half_width: float

    def __post_init__(self) -> None:
        _finite("half_width [m]", self.half_width, 1e-4, 0.5)


@dataclasses.dataclass(frozen=True)
class SetAssistance(Command):
    """Overall assistance level: the fraction of the field F_total applied, in [0, 1] (0–100 %)."""

    level: float

    def __post_init__(self) -> None:
        _finite("level", self.level, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class SetCompensation(Command):
    """Level of the model compensation Y â, in [0, 1] (0–100 %); separate from the field's level."""

    level: float

    def __post_init__(self) -> None:
        _finite("level", self.level, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class Stop(Command):
    """STOP: zero torque from the next tick, disarm, adaptation frozen; latched until ResetFault, then Arm.

    Any client may send it, whoever holds control. It is not an emergency stop (docs/safety.md).
    """


@dataclasses.dataclass(frozen=True)
class Arm(Command):
    """Arm: torque ramps in from zero over the loop's arming time (refused while a fault or STOP holds)."""


@dataclasses.dataclass(frozen=True)
class Disarm(Command):
    """Disarm: zero torque from the next tick (no fault; Arm brings it back with the ramp)."""


@dataclasses.dataclass(frozen=True)
class SetSafetyLimits(Command):
    """New safety limits for the supervisor: lowering any applies at once; raising any needs the
    system disarmed (and on hardware they must lie inside the device's own limits)."""

    limits: SafetyLimits

    def __post_init__(self) -> None:
        if not isinstance(self.limits, SafetyLimits):
            raise InvalidParameter(f"limits must be a safety.SafetyLimits, got {type(self.limits).__name__}")


@dataclasses.dataclass(frozen=True)
class Pause(Command):
    """Hold: zero torque, adaptation frozen, the simulated leg frozen in place (on hardware: disarm)."""


@dataclasses.dataclass(frozen=True)
class Resume(Command):
    """End a pause."""


@dataclasses.dataclass(frozen=True)
class ResetPose(Command):
    """Put the simulated leg at q [rad] at rest (simulation only)."""

    q: tuple[float, float]
    simulation_only: ClassVar[bool] = True

    def __post_init__(self) -> None:
        try:
            q = tuple(float(v) for v in self.q)
        except (TypeError, ValueError):
            q = ()
        if len(q) != 2 or not all(math.isfinite(v) for v in q):
            raise InvalidParameter(f"q must be two finite joint angles [rad], got {self.q!r}")
        object.__setattr__(self, "q", q)


@dataclasses.dataclass(frozen=True)
class ResetAdaptation(Command):
    """Restart adaptation from â = a_hat (None: the controller's initial estimate, zeros by default)."""

    a_hat: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.a_hat is not None:
            try:
                arr = np.asarray(self.a_hat, dtype=float)
            except (TypeError, ValueError):
                arr = np.empty(0)
            if arr.shape != (8,) or not np.all(np.abs(arr) <= PARAMETER_LIMIT):  # NaN fails too
                raise InvalidParameter(
                    f"a_hat must be 8 finite numbers within ±{PARAMETER_LIMIT:g}, got {self.a_hat!r}"
                )
            object.__setattr__(self, "a_hat", tuple(float(v) for v in arr))


@dataclasses.dataclass(frozen=True)
class LoadSettings(Command):
    """A preset's settings, all applied at one tick boundary or none (a load is never half-applied).

    The gains and both levels ramp as their own commands do; ``patient`` (simulation only)
    replaces the simulated patient and ``a_hat`` restarts adaptation from it, when given.
    """

    gains: FieldGains
    assistance: float
    compensation: float
    patient: PatientModel | None = None
    a_hat: tuple[float, ...] | None = None
    progression: ProgressionSettings | None = None
    """The preset's progressive assistance settings (None: the loop's stay)."""
    catch_cycles: CatchSettings | None = None
    """The preset's catch-cycle settings (None: the loop's stay)."""

    def __post_init__(self) -> None:
        if self.progression is not None and not isinstance(self.progression, ProgressionSettings):
            raise InvalidParameter("progression must be ProgressionSettings")
        if self.catch_cycles is not None and not isinstance(self.catch_cycles, CatchSettings):
            raise InvalidParameter("catch_cycles must be CatchSettings")
        if not isinstance(self.gains, FieldGains):
            raise InvalidParameter(f"gains must be a FieldGains, got {type(self.gains).__name__}")
        _finite("assistance", self.assistance, 0.0, 1.0)
        _finite("compensation", self.compensation, 0.0, 1.0)
        if self.patient is not None and not isinstance(self.patient, PatientModel):
            raise InvalidParameter(f"patient must be a PatientModel, got {type(self.patient).__name__}")
        if self.a_hat is not None:
            object.__setattr__(self, "a_hat", ResetAdaptation(self.a_hat).a_hat)


@dataclasses.dataclass(frozen=True)
class FreezeAdaptation(Command):
    """Hold â where it is."""


@dataclasses.dataclass(frozen=True)
class UnfreezeAdaptation(Command):
    """Resume adaptation."""


@dataclasses.dataclass(frozen=True)
class SetMode(Command):
    """Controller mode: adaptive, known (simulation only: needs the true a), field_only, none."""

    mode: Mode

    def __post_init__(self) -> None:
        if self.mode not in CONTROL_MODES:
            raise InvalidParameter(f"mode must be one of {CONTROL_MODES}, got {self.mode!r}")

    @property
    def needs_simulation(self) -> bool:
        return self.mode == "known"


@dataclasses.dataclass(frozen=True)
class Push(Command):
    """An external force at the foot (simulation only): size [N] along direction [rad] (clockwise from +y)."""

    force: float
    direction: float
    duration: float
    simulation_only: ClassVar[bool] = True

    def __post_init__(self) -> None:
        _finite("force [N]", self.force, 0.0, 500.0)
        _finite("direction [rad]", self.direction, -2 * math.pi, 2 * math.pi)
        _finite("duration [s]", self.duration, 0.0, 5.0)


@dataclasses.dataclass(frozen=True)
class SetPatient(Command):
    """Replace the simulated patient model (simulation only)."""

    patient: PatientModel
    simulation_only: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if not isinstance(self.patient, PatientModel):
            raise InvalidParameter(f"patient must be a PatientModel, got {type(self.patient).__name__}")


@dataclasses.dataclass(frozen=True)
class SetSpeedFactor(Command):
    """Run the loop at this multiple of real time, 0.1–10 (simulation only)."""

    factor: float
    simulation_only: ClassVar[bool] = True

    def __post_init__(self) -> None:
        _finite("factor", self.factor, 0.1, 10.0)


@dataclasses.dataclass(frozen=True)
class ResetFault(Command):
    """Clear a latched fault or STOP (an operator's explicit act; nothing clears one by itself).

    The loop stays disarmed: torque comes back only with ``Arm`` (no automatic restart)."""


@dataclasses.dataclass(frozen=True)
class StartProgression(Command):
    """Progressive assistance from the next cycle (``control.progression``): the field's level steps with the
    patient's tracking, from the level in force. ``settings``: None for the loop's own (the preset's, or the last
    ``SetProgressionSettings``). On hardware only with ``on_hardware`` in them."""

    settings: ProgressionSettings | None = None

    def __post_init__(self) -> None:
        if self.settings is not None and not isinstance(self.settings, ProgressionSettings):
            raise InvalidParameter("settings must be ProgressionSettings (or None: the loop's own)")


@dataclasses.dataclass(frozen=True)
class SetProgressionSettings(Command):
    """The targets and steps progressive assistance uses from now (a progression that runs goes on under them)."""

    settings: ProgressionSettings

    def __post_init__(self) -> None:
        if not isinstance(self.settings, ProgressionSettings):
            raise InvalidParameter("settings must be ProgressionSettings")


@dataclasses.dataclass(frozen=True)
class StopProgression(Command):
    """End progressive assistance; the field's level stays where it is (the holder sets it from here)."""


@dataclasses.dataclass(frozen=True)
class PauseProgression(Command):
    """Hold progressive assistance where it is (``paused`` True) or let it go on (False)."""

    paused: bool


@dataclasses.dataclass(frozen=True)
class StartCatchCycles(Command):
    """Catch cycles from the next cycle (``runtime.catch_cycles``). ``settings``: None for the loop's own. On
    hardware only with ``on_hardware`` in them."""

    settings: CatchSettings | None = None

    def __post_init__(self) -> None:
        if self.settings is not None and not isinstance(self.settings, CatchSettings):
            raise InvalidParameter("settings must be CatchSettings (or None: the loop's own)")


@dataclasses.dataclass(frozen=True)
class SetCatchSettings(Command):
    """How often, how low and how safely catch cycles go, from now (a catch under way keeps the level it returns to,
    and is judged by the new abort bound)."""

    settings: CatchSettings

    def __post_init__(self) -> None:
        if not isinstance(self.settings, CatchSettings):
            raise InvalidParameter("settings must be CatchSettings")


@dataclasses.dataclass(frozen=True)
class StopCatchCycles(Command):
    """End catch cycles; one under way ramps back to the level in force."""


@dataclasses.dataclass(frozen=True)
class StartRecording(Command):
    """Record the session from the next tick: ``<directory>/<name>.rows``, ``.json``, ``.events.jsonl``
    (``recording.Recorder``)."""

    directory: str
    name: str

    def __post_init__(self) -> None:
        if not isinstance(self.directory, str) or not isinstance(self.name, str):
            raise InvalidParameter("directory and name must be strings")


@dataclasses.dataclass(frozen=True)
class StopRecording(Command):
    """Stop the recording (its files are finished in the background)."""


@dataclasses.dataclass(frozen=True)
class CommandResult:
    """What the loop said of a command."""

    accepted: bool
    reason: str = ""
    tick: int = -1
    """The tick at whose start it was applied (−1 if rejected)."""


NOTE_MAX_CHARS = 500
LABEL_MAX_CHARS = 40


@dataclasses.dataclass(frozen=True)
class Note(Command):
    """A note or a one-click mark for the session's event log, at the tick it reaches the loop; it changes nothing
    else. ``label`` is the mark's ("fatigue", "pain reported" ...), empty for a free-text note; ``text`` is the
    note's (or a mark's comment). Printable text only, ``NOTE_MAX_CHARS`` and ``LABEL_MAX_CHARS`` at most."""

    text: str = ""
    label: str = ""

    def __post_init__(self) -> None:
        for name, value, most in (("text", self.text, NOTE_MAX_CHARS), ("label", self.label, LABEL_MAX_CHARS)):
            if not isinstance(value, str) or len(value) > most or not value.isprintable():
                raise InvalidParameter(f"a note's {name} must be printable text of at most {most} characters")
        if not (self.text.strip() or self.label.strip()):
            raise InvalidParameter("a note needs a text or a mark's label")


def applies_to_hardware(cmd: Command) -> tuple[bool, str]:
    """(True, "") when ``cmd`` may run on hardware, else (False, reason)."""
    if cmd.simulation_only or (isinstance(cmd, SetMode) and cmd.needs_simulation):
        return False, f"{type(cmd).__name__} applies to the simulated leg only, not to hardware"
    if isinstance(cmd, LoadSettings) and cmd.patient is not None:
        return False, "LoadSettings with a simulated patient applies to the simulated leg only, not to hardware"
    return True, ""
