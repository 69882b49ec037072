"""The dashboard's editable settings: label with unit, GUI units, and how a value becomes a loop command.

One row per control. ``read`` gives the value to display from the loop's status (SI inside,
GUI units here: cm, mm, %, degrees); ``command`` turns an edited value into a validated command or
raises with a message naming the field. Nothing here touches viser, so the rules are tested directly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import ValidationError

from exoffc_core.control.gains import (
    CADENCE_RANGE_STEPS_PER_MIN,
    DEFAULT_CADENCE_STEPS_PER_MIN,
    MAX_FORGETTING_RATE,
    AdaptationGains,
    FieldGains,
    check_sampled,
    cycles_per_second,
    steps_per_minute,
)
from exoffc_core.control.progression import ProgressionSettings
from exoffc_core.errors import InvalidParameter
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.catch_cycles import CatchSettings
from exoffc_core.runtime.status import LoopStatus
from exoffc_core.sim.patient import PatientModel

MODE_LABELS = {"adaptive": "adaptive", "known": "known model", "field_only": "field only", "none": "no assistance"}
"""Dropdown label of each controller mode (``exoffc_core.control.law.CONTROL_MODES``)."""
MODE_BY_LABEL = {v: k for k, v in MODE_LABELS.items()}


@dataclasses.dataclass(frozen=True)
class Setting:
    """One editable control."""

    key: str
    label: str
    """Shown in the GUI, with its unit."""
    folder: str
    kind: str
    """"number", "slider", "dropdown" or "checkbox"."""
    read: Callable[[LoopStatus, dict], Any]
    """(loop status, session-local values) → displayed value (GUI units)."""
    command: Callable[[Any, LoopStatus, dict, float], C.Command]
    """(value, loop status, session-local values, loop rate [Hz]) → command; raises on an invalid value."""
    bounds: tuple[float, float, float] | None = None
    """(min, max, step) of a slider."""
    options: tuple[str, ...] = ()
    simulated_only: bool = False
    hint: str = ""


def explain(exc: Exception) -> str:
    """A short message from a pydantic ``ValidationError`` or an ``InvalidParameter``."""
    if isinstance(exc, ValidationError):
        parts = []
        for err in exc.errors():
            where = ".".join(str(x) for x in err.get("loc", ())) or "value"
            parts.append(f"{where}: {err.get('msg', '')}")
        return "; ".join(parts)
    return str(exc)


def _number(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameter(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise InvalidParameter(f"{name} must be finite, got {value!r}")
    return v


def gains_of(status: LoopStatus) -> FieldGains:
    return status.gains


def _gain(field: str, factor: float, name: str):
    """A gain edit: the GUI value × ``factor`` is the SI value of ``FieldGains.field``; checked at the loop rate."""

    def command(value, status, local, rate_hz):
        v = _number(value, name) * factor
        if field == "normal_exponent":
            if v != round(v):
                raise InvalidParameter(f"{name} must be an odd whole number, got {value!r}")
            v = int(round(v))
        gains = gains_of(status).replace(**{field: v})
        check_sampled(gains, rate_hz)
        return C.SetGains(gains)

    return command


def _read_gain(field: str, factor: float):
    return lambda status, local: getattr(gains_of(status), field) / factor


def adaptation_with(status: LoopStatus, local: dict, scale: float, factors: tuple[float, ...]) -> AdaptationGains:
    """P = scale · D^½ P₀ D^½, D = diag(factors), from the session's base P₀ (stays symmetric positive definite)."""
    if not (np.isfinite(scale) and scale > 0):
        raise InvalidParameter(f"adaptation gain scale must be a positive number, got {scale!r}")
    f = np.asarray(factors, dtype=float)
    if f.shape != (8,) or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise InvalidParameter("adaptation factors must be 8 positive numbers")
    base = np.asarray(local["base_P"])
    root = np.sqrt(f)
    P = scale * (root[:, None] * base * root[None, :])
    return AdaptationGains.model_validate({**gains_of(status).adaptation.model_dump(), "gain": P.tolist()})


def _read_factor(i: int):
    return lambda status, local: local["P_factors"][i]


def _p_scale_command(value, status, local, rate_hz):
    scale = _number(value, "Adaptation gain scale")
    if not (1e-3 <= scale <= 1e3):
        raise InvalidParameter(f"Adaptation gain scale must be in [0.001, 1000], got {scale}")
    return C.SetGains(gains_of(status).replace(adaptation=adaptation_with(status, local, scale, local["P_factors"])))


def _p_factor(i: int):
    def command(value, status, local, rate_hz):
        f = _number(value, f"factor a{i + 1}")
        if not (1e-3 <= f <= 1e3):
            raise InvalidParameter(f"factor a{i + 1} must be in [0.001, 1000], got {f}")
        factors = list(local["P_factors"])
        factors[i] = f
        adaptation = adaptation_with(status, local, local["P_scale"], tuple(factors))
        return C.SetGains(gains_of(status).replace(adaptation=adaptation))

    return command


def _read_forgetting(status, local) -> float:
    return gains_of(status).adaptation.gravity_forgetting


def _forgetting_command(value, status, local, rate_hz):
    """ρ [1/s] for the gravity estimates a5–a8; the inertial ones keep theirs (formulation §Extension 2)."""
    rho = _number(value, "Forgetting rate")
    if not (0.0 <= rho <= MAX_FORGETTING_RATE):
        raise InvalidParameter(f"Forgetting rate must be in [0, {MAX_FORGETTING_RATE:g}] 1/s, got {rho}")
    gains = gains_of(status)
    return C.SetGains(gains.replace(adaptation=gains.adaptation.with_gravity_forgetting(rho)))


def _patient(field: str, factor: float, name: str):
    def command(value, status, local, rate_hz):
        if status.patient is None:
            raise InvalidParameter("the patient settings apply to the simulated leg only")
        v = _number(value, name) * factor
        current = status.patient.model_dump()
        if field == "spasticity":
            current["spasticity"] = (v, v)
        else:
            current[field] = v
        return C.SetPatient(PatientModel.model_validate(current))

    return command


def _read_patient(field: str, factor: float):
    def read(status, local):
        p = status.patient
        if p is None:
            return 0.0
        v = p.spasticity[1] if field == "spasticity" else getattr(p, field)
        return v / factor

    return read


def _level(cls, name: str):
    def command(value, status, local, rate_hz):
        pct = _number(value, name)
        if not (0.0 <= pct <= 100.0):
            raise InvalidParameter(f"{name} must be in [0, 100] %, got {pct}")
        return cls(pct / 100.0)

    return command


def _mode_command(value, status, local, rate_hz):
    if value not in MODE_BY_LABEL:
        raise InvalidParameter(f"mode must be one of {tuple(MODE_BY_LABEL)}, got {value!r}")
    return C.SetMode(MODE_BY_LABEL[value])


def _speed_command(value, status, local, rate_hz):
    return C.SetSpeedFactor(_number(value, "Speed factor"))


TIMING_LABELS = {"constant": "constant speed (K_ft / K_dt)", "natural": "natural (cadence)"}
"""Dropdown label of each timing of the field: the paper's constant speed, or the normative speed profile c(σ)."""
CADENCE_RANGE = CADENCE_RANGE_STEPS_PER_MIN
"""[steps/min] the cadence control offers: what ``FieldGains.cadence`` accepts."""


def cadence_top(highest_cadence: float | None) -> float:
    """The top of the cadence control [steps/min] on a path made for up to ``highest_cadence`` [cycles/s]
    (``GaitPath.highest_cadence``; None: the control's own top): the whole steps/min within it, so the slider never
    offers a cadence the loop would refuse."""
    if highest_cadence is None:
        return CADENCE_RANGE[1]
    return float(min(CADENCE_RANGE[1], max(CADENCE_RANGE[0], math.floor(steps_per_minute(highest_cadence)))))


def _cadence_of(gains: FieldGains) -> float:
    # The cadence shown [steps/min]: the set's own, or at constant speed the natural set's default (what Timing:
    # natural then starts with).
    return round(gains.steps_per_min if gains.steps_per_min is not None else DEFAULT_CADENCE_STEPS_PER_MIN, 6)


def _timing_command(value, status, local, rate_hz):
    if value not in TIMING_LABELS.values():
        raise InvalidParameter(f"timing must be one of {tuple(TIMING_LABELS.values())}, got {value!r}")
    gains = gains_of(status)
    natural = value == TIMING_LABELS["natural"]
    cadence = cycles_per_second(_cadence_of(gains)) if natural else None
    return C.SetGains(gains.replace(cadence=cadence))


def _cadence_command(value, status, local, rate_hz):
    steps = _number(value, "Cadence")
    if not gains_of(status).natural_timing:
        if steps == _cadence_of(gains_of(status)):
            return C.SetGains(gains_of(status))  # the value shown, sent back: nothing changes
        raise InvalidParameter("Cadence applies with natural timing: set Timing to natural (cadence) first")
    if not (CADENCE_RANGE[0] <= steps <= CADENCE_RANGE[1]):
        lo, hi = CADENCE_RANGE
        raise InvalidParameter(f"Cadence must be in [{lo:g}, {hi:g}] steps/min, got {steps}")
    gains = gains_of(status).replace(cadence=cycles_per_second(steps))
    check_sampled(gains, rate_hz)
    return C.SetGains(gains)


def _freeze_command(value, status, local, rate_hz):
    return C.FreezeAdaptation() if bool(value) else C.UnfreezeAdaptation()


def _progression_on(value, status, local, rate_hz):
    return C.StartProgression() if bool(value) else C.StopProgression()


def _progression_pause(value, status, local, rate_hz):
    if status.progression is None:
        if not value:
            return C.StopProgression()  # unticked while off: nothing to hold (the loop accepts Stop when off)
        raise InvalidParameter("progressive assistance is not on: turn it on first")
    return C.PauseProgression(bool(value))


def _schedule_field(model: type, current: Callable[[LoopStatus], Any], make: Callable, field: str, factor: float,
                    name: str, whole: bool = False):  # fmt: skip
    """An edit of one field of the progression's or the catch cycles' settings: GUI value × ``factor`` is SI."""

    def command(value, status, local, rate_hz):
        v = _number(value, name)
        if whole:
            if v != round(v):
                raise InvalidParameter(f"{name} must be a whole number, got {value!r}")
            v = int(round(v))
        else:
            v = v * factor
        return make(model.model_validate({**current(status).model_dump(), field: v}))

    def read(status, local):
        v = getattr(current(status), field)
        return v if whole else round(v / factor, 9)

    return read, command


def _progression_field(field: str, factor: float, name: str, whole: bool = False):
    return _schedule_field(ProgressionSettings, lambda s: s.progression_settings, C.SetProgressionSettings, field,
                           factor, name, whole)  # fmt: skip


def _catch_field(field: str, factor: float, name: str, whole: bool = False):
    return _schedule_field(CatchSettings, lambda s: s.catch_settings, C.SetCatchSettings, field, factor, name, whole)


def _catch_on(value, status, local, rate_hz):
    return C.StartCatchCycles() if bool(value) else C.StopCatchCycles()


def _row(key: str, label: str, pair, hint: str = "") -> Setting:
    read, command = pair
    return Setting(key, label, "Progression", "number", read, command, hint=hint)


SETTINGS: tuple[Setting, ...] = (
    Setting("speed", "Speed factor [× real time]", "Session", "number",
            lambda s, l: s.speed_factor, _speed_command, simulated_only=True),
    Setting("mode", "Mode", "Session", "dropdown",
            lambda s, l: MODE_LABELS[s.mode], _mode_command, options=tuple(MODE_LABELS.values())),
    Setting("assistance", "Field assistance level [%]", "Assistance", "slider",
            lambda s, l: round(100.0 * s.assistance, 6), _level(C.SetAssistance, "Field assistance level"),
            bounds=(0.0, 100.0, 1.0),
            hint="scales the force field F_total; with progressive assistance on it moves by itself, and a level "
            "set here overrides it"),
    Setting("compensation", "Model compensation level [%]", "Assistance", "slider",
            lambda s, l: round(100.0 * s.compensation, 6), _level(C.SetCompensation, "Model compensation level"),
            bounds=(0.0, 100.0, 1.0),
            hint="scales the learned compensation Y â; below 100 % adaptation holds (â is not learned)"),
    Setting("timing", "Timing", "Assistance", "dropdown",
            lambda s, l: TIMING_LABELS["natural" if s.gains.natural_timing else "constant"], _timing_command,
            options=tuple(TIMING_LABELS.values()),
            hint="natural: the field follows the normative speed profile along the path, slow at heel strike"),
    Setting("cadence", "Cadence [steps/min]", "Assistance", "slider",
            lambda s, l: _cadence_of(s.gains), _cadence_command, bounds=(*CADENCE_RANGE, 1.0),
            hint="with natural timing; gait cycle = 120 / cadence s"),
    Setting("D_t", "Tunnel half-width D_t [cm]", "Assistance", "number",
            _read_gain("tunnel_half_width", 0.01), _gain("tunnel_half_width", 0.01, "Tunnel half-width D_t")),
    Setting("K_ft", "Tangential push K_ft [N]", "Assistance", "number",
            _read_gain("tangential_push", 1.0), _gain("tangential_push", 1.0, "K_ft")),
    Setting("K_dt", "Tangential damping K_dt [N·s/m]", "Assistance", "number",
            _read_gain("tangential_damping", 1.0), _gain("tangential_damping", 1.0, "K_dt")),
    Setting("K_dn", "Normal damping K_dn [N·s/m]", "Assistance", "number",
            _read_gain("normal_damping", 1.0), _gain("normal_damping", 1.0, "K_dn")),
    Setting("D_n", "Normal scale D_n [mm]", "Assistance", "number",
            _read_gain("normal_scale", 0.001), _gain("normal_scale", 0.001, "D_n")),
    Setting("n", "Normal exponent n [odd]", "Assistance", "number",
            _read_gain("normal_exponent", 1.0), _gain("normal_exponent", 1.0, "n")),
    Setting("P_scale", "Adaptation gain scale [×]", "Adaptation", "number",
            lambda s, l: l["P_scale"], _p_scale_command),
    *(
        Setting(f"P_factor_{i + 1}", f"P factor a{i + 1} [×]", "Adaptation", "number", _read_factor(i), _p_factor(i))
        for i in range(8)
    ),
    Setting("freeze", "Freeze adaptation", "Adaptation", "checkbox", lambda s, l: s.frozen, _freeze_command),
    Setting("forgetting", "Forgetting rate a5–a8 [1/s]", "Adaptation", "number", _read_forgetting,
            _forgetting_command, hint="the gravity estimates decay at this rate where the patient does not need "
            "them (0: Eq. 33 as in the paper); on hardware only where the preset allows it"),
    Setting("effort", "Patient effort [%]", "Patient", "slider",
            _read_patient("effort", 0.01), _patient("effort", 0.01, "Patient effort"),
            bounds=(0.0, 100.0, 1.0), simulated_only=True),
    Setting("knee_strength", "Knee flexion strength [%]", "Patient", "slider",
            _read_patient("knee_flexion_strength", 0.01),
            _patient("knee_flexion_strength", 0.01, "Knee flexion strength"),
            bounds=(0.0, 100.0, 1.0), simulated_only=True),
    Setting("hip_strength", "Hip flexion strength [%]", "Patient", "slider",
            _read_patient("hip_flexion_strength", 0.01), _patient("hip_flexion_strength", 0.01, "Hip flexion strength"),
            bounds=(0.0, 100.0, 1.0), simulated_only=True),
    Setting("spasticity", "Spasticity, hip and knee [N·m·s/rad]", "Patient", "number",
            _read_patient("spasticity", 1.0), _patient("spasticity", 1.0, "Spasticity"), simulated_only=True,
            hint="resists joint speeds above the threshold"),
    Setting("tremor", "Tremor amplitude [N·m]", "Patient", "number",
            _read_patient("tremor_amplitude", 1.0), _patient("tremor_amplitude", 1.0, "Tremor amplitude"),
            simulated_only=True),
    Setting("entrainment", "Entrainment to the leg [1/s]", "Patient", "number",
            _read_patient("entrainment", 1.0), _patient("entrainment", 1.0, "Entrainment"), simulated_only=True,
            hint="how fast the patient's gait clock falls into the leg's rhythm (0: their own clock only)"),
    Setting("progression", "Progressive assistance", "Progression", "checkbox",
            lambda s, l: s.progression is not None, _progression_on,
            hint="the field level steps down after N cycles on target and back up after M off; on hardware only "
            "where the preset allows it"),
    Setting("progression_pause", "Pause progression", "Progression", "checkbox",
            lambda s, l: s.progression is not None and s.progression.paused, _progression_pause,
            hint="hold the level where it is (a fault pauses it too)"),
    _row("progression_rms", "Target: RMS |d| per cycle [mm]", _progression_field("rms_target", 1e-3, "RMS target")),
    _row("progression_peak", "Target: peak |d| per cycle [mm]", _progression_field("peak_target", 1e-3,
         "Peak target")),
    _row("progression_n", "Cycles on target before a step down, N [cycles]",
         _progression_field("cycles_on_target", 1, "N", whole=True)),
    _row("progression_m", "Cycles off target before a step up, M [cycles]",
         _progression_field("cycles_off_target", 1, "M", whole=True)),
    _row("progression_step", "Step [points]", _progression_field("step", 0.01, "Step")),
    _row("progression_floor", "Floor: lowest field level [%]", _progression_field("floor", 0.01, "Floor")),
    _row("progression_ceiling", "Ceiling: highest field level [%]", _progression_field("ceiling", 0.01, "Ceiling")),
    Setting("catch", "Catch cycles", "Progression", "checkbox", lambda s, l: s.catch is not None, _catch_on,
            hint="every K cycles one at a reduced field level: what the patient does with less help; aborted past "
            "the |d| bound"),
    _row("catch_every", "Catch one cycle in K [cycles]", _catch_field("every", 1, "K", whole=True)),
    _row("catch_level", "Catch field level [%]", _catch_field("level", 0.01, "Catch level")),
    _row("catch_abort", "Catch abort bound |d| [mm]", _catch_field("abort_d", 1e-3, "Catch abort bound")),
)  # fmt: skip
BY_KEY = {s.key: s for s in SETTINGS}
