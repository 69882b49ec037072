"""Patient presets: the per-patient tuning that persists, with the learned compensation and its context.

A preset file is JSON (``Preset``, schema version ``SCHEMA_VERSION``). Lengths are SI; joint
ranges are in degrees, named so (files are an edge, like the GUI). Unknown keys, NaN or infinite
numbers and values out of range are refused with a message naming the field; older versions load
through ``migrate``. ``PresetStore`` (``preset_store``) keeps the files.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from exoffc_core.control.gains import FieldGains
from exoffc_core.control.progression import ProgressionSettings
from exoffc_core.conventions import LegSide
from exoffc_core.errors import ExoffcError
from exoffc_core.hardware.device_limits import DEVICE_RANGE_DEG, DEVICE_TORQUE_LIMIT
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.leg_model import PARAMETER_LIMIT
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.presets.session_goal import SessionGoal
from exoffc_core.runtime.catch_cycles import CatchSettings
from exoffc_core.sim.patient import PatientModel
from exoffc_core.user_files import UnreadableFile, parse_json

SCHEMA_VERSION = 2
"""Version written today. Version 1 (the first layout, flat field gains, no learned block) migrates."""
MAX_FILE_BYTES = 256 * 1024
"""A preset file larger than this is refused before it is parsed."""


class PresetError(ExoffcError):
    """A preset that cannot be read, validated, written or found; nothing was applied or overwritten."""


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(microsecond=0)


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


def path_hash(path: GaitPath) -> str:
    """SHA-256 of the path's geometry (its samples to 0.1 µm), so a learned â is tied to one path."""
    samples = np.round(path.sample(512) * 1e7).astype(np.int64)
    return hashlib.sha256(samples.tobytes() + repr((path.l1, path.l2)).encode()).hexdigest()


class PresetLimits(_Strict):
    """Per-joint limits of this patient as a preset file stores them (degrees, inside the device's own);
    ``presets.apply.preset_safety`` turns them into the supervisor's ``safety.supervise.SafetyLimits``."""

    q1_range_deg: tuple[float, float] = Field((100.0, 260.0), description="thigh angle q1 range [deg]")
    q2_range_deg: tuple[float, float] = Field((2.0, 110.0), description="knee angle q2 range [deg]")
    torque_limit_Nm: tuple[float, float] = Field((100.0, 100.0), description="(hip, knee) torque limits [N·m]")

    @model_validator(mode="after")
    def _inside_device(self) -> PresetLimits:
        for name, (lo, hi), (dlo, dhi) in (
            ("q1_range_deg", self.q1_range_deg, DEVICE_RANGE_DEG[0]),
            ("q2_range_deg", self.q2_range_deg, DEVICE_RANGE_DEG[1]),
        ):
            if not lo < hi:
                raise ValueError(f"{name}: the lower end must be below the upper, got ({lo}, {hi})")
            if lo < dlo or hi > dhi:
                raise ValueError(f"{name}: ({lo}, {hi}) lies outside the device's range ({dlo}, {dhi}) deg")
        for joint, limit, dev in zip(("hip", "knee"), self.torque_limit_Nm, DEVICE_TORQUE_LIMIT):
            if not 0.0 < limit <= dev:
                raise ValueError(f"torque_limit_Nm: the {joint} limit must be in (0, {dev}] N·m, got {limit}")
        return self


class LearnedCompensation(_Strict):
    """An estimate â learned online, with the context it is valid in (a compensation, not a leg model)."""

    a_hat: tuple[float, ...] = Field(description="â, 8 values (a1–a4 [kg·m²], a5–a8 [N·m])")
    thigh_length: float = Field(gt=0.2, lt=0.7, description="l1 [m] it was learned with")
    shank_length: float = Field(gt=0.2, lt=0.7, description="l2 [m] it was learned with")
    path_id: str = Field(max_length=300)
    path_hash: str = Field(pattern=r"^[0-9a-f]{64}$")
    gains: FieldGains = Field(description="the gains it was learned under (bounds included)")
    learned_at: dt.datetime
    learning_time_s: float = Field(ge=0.0, le=1e7, description="how long it was learned [s]")
    final_rms_d_m: float = Field(ge=0.0, le=1.0, description="RMS |d| of the last cycle while learning [m]")

    @field_validator("a_hat")
    @classmethod
    def _eight(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if len(v) != 8 or not all(abs(x) <= PARAMETER_LIMIT for x in v):  # NaN fails too
            raise ValueError(f"a_hat must be 8 finite numbers within ±{PARAMETER_LIMIT:g}, got {v}")
        return v

    def matches(self, l1: float, l2: float, path: GaitPath) -> list[str]:
        """What differs from the context ``(l1, l2, path)``: an empty list means it may warm-start there."""
        out = []
        if abs(l1 - self.thigh_length) > 1e-6:
            out.append(f"thigh length {self.thigh_length:.4f} m learned, {l1:.4f} m now")
        if abs(l2 - self.shank_length) > 1e-6:
            out.append(f"shank length {self.shank_length:.4f} m learned, {l2:.4f} m now")
        if path_hash(path) != self.path_hash:
            out.append(f"path {self.path_id} learned, a different path now")
        return out

    def within_bounds(self, gains: FieldGains) -> list[str]:
        """The estimates outside the adaptation box of ``gains`` (empty: all inside)."""
        ad = gains.adaptation
        if ad.lower_bound is None or ad.upper_bound is None:
            return []
        return [
            f"a{i + 1} = {a:.4g} outside [{lo:.4g}, {hi:.4g}]"
            for i, (a, lo, hi) in enumerate(zip(self.a_hat, ad.lower_bound, ad.upper_bound))
            if not lo <= a <= hi
        ]


class Preset(_Strict):
    """One patient's tuning (schema version 2; ``progression``, ``catch_cycles``, ``session_goal`` and ``leg_side``
    came later in version 2, with defaults, so files without them load unchanged)."""

    schema_version: Literal[2] = 2
    patient_id: str = Field(pattern=r"^[A-Za-z0-9_-]{1,32}$", description="pseudonymous id (no names)")
    display_name: str = Field(max_length=80)
    thigh_length: float = Field(0.494, gt=0.2, lt=0.7, description="l1 [m], measured (default: the paper's Table 1)")
    shank_length: float = Field(0.405, gt=0.2, lt=0.7, description="l2 [m], measured")
    leg_side: LegSide = Field(
        "right", description="the leg the device drives: the exports' names and event context (a preset from "
        "before it reads as right)")  # fmt: skip
    path: PathChoice = Field(default_factory=PathChoice)
    gains: FieldGains = Field(default_factory=FieldGains)
    assistance: float = Field(1.0, ge=0.0, le=1.0, description="field assistance level [0, 1]")
    compensation: float = Field(1.0, ge=0.0, le=1.0, description="model compensation level [0, 1]")
    learned: LearnedCompensation | None = None
    safety: PresetLimits = Field(default_factory=PresetLimits)
    progression: ProgressionSettings = Field(
        default_factory=ProgressionSettings, description="progressive assistance's targets and steps (off until "
        "the holder turns it on in the session; on hardware only with on_hardware)")  # fmt: skip
    catch_cycles: CatchSettings = Field(
        default_factory=CatchSettings, description="catch cycles' period and level (off until the holder turns "
        "them on; on hardware only with on_hardware)")  # fmt: skip
    session_goal: SessionGoal = Field(
        default_factory=SessionGoal, description="the session's goal in steps or time, for the screens (the loop "
        "never reads it)")  # fmt: skip
    simulated_patient: PatientModel | None = Field(None, description="the simulated leg's patient (simulation only)")
    notes: str = Field("", max_length=4000)
    created: dt.datetime = Field(default_factory=_now)
    modified: dt.datetime = Field(default_factory=_now)

    @model_validator(mode="after")
    def _consistent(self) -> Preset:
        if self.simulated_patient is not None:
            leg = self.simulated_patient.leg_params()
            for name, mine, theirs in (("thigh_length", self.thigh_length, leg.thigh_length),
                                       ("shank_length", self.shank_length, leg.shank_length)):  # fmt: skip
                if abs(mine - theirs) > 1e-6:
                    raise ValueError(f"{name}: {mine} m, but the simulated patient's is {theirs:.6f} m")
        if self.learned is not None and len(self.learned.a_hat) != 8:
            raise ValueError("learned.a_hat: 8 values")
        return self


def migrate(data: dict[str, Any]) -> dict[str, Any]:
    """Bring a parsed preset of an older schema version to ``SCHEMA_VERSION`` (a new dict).

    Version 1 kept the field gains flat (``K_ft``, ``K_dt``, ``K_dn``, ``D_t``, ``D_n``, ``n``),
    the assistance level in percent, and had no learned block or safety limits.
    """
    version = data.get("schema_version")
    if version == SCHEMA_VERSION:
        return dict(data)
    if isinstance(version, bool) or version != 1:
        raise PresetError(f"schema_version {version!r} is not known (this version reads 1 and {SCHEMA_VERSION})")
    old = dict(data)
    flat = {"K_ft": "tangential_push", "K_dt": "tangential_damping", "K_dn": "normal_damping",
            "D_t": "tunnel_half_width", "D_n": "normal_scale", "n": "normal_exponent"}  # fmt: skip
    gains = FieldGains().model_dump(mode="json")
    for key, field in flat.items():
        if key in old:
            gains[field] = old.pop(key)
    out = {k: v for k, v in old.items() if k not in ("schema_version", "assistance_pct")}
    out["gains"] = gains
    if "assistance_pct" in old:
        out["assistance"] = old["assistance_pct"] / 100.0
    out["schema_version"] = SCHEMA_VERSION
    return out


def parse_preset(text: str | bytes, source: str = "preset") -> Preset:
    """Parse and validate a preset file's text (any known version); raises ``PresetError`` naming the field."""
    if len(text) > MAX_FILE_BYTES:
        raise PresetError(f"{source}: {len(text)} bytes is larger than the {MAX_FILE_BYTES} allowed")
    try:
        # Bounded nesting, duplicate keys refused; NaN and Infinity tokens parse to floats here and are
        # refused by validation, naming the field.
        data = parse_json(text, source)
    except UnreadableFile as exc:
        raise PresetError(str(exc)) from None
    if not isinstance(data, dict):
        raise PresetError(f"{source}: a preset is a JSON object, got {type(data).__name__}")
    try:
        data = migrate(data)
    except PresetError as exc:
        raise PresetError(f"{source}: {exc}") from None
    try:
        return Preset.model_validate(data)
    except ValidationError as exc:
        raise PresetError(f"{source}: {_explain(exc)}") from None


def _explain(exc: ValidationError) -> str:
    return "; ".join(f"{'.'.join(str(x) for x in e['loc']) or 'value'}: {e['msg']}" for e in exc.errors())


def dump_preset(preset: Preset) -> str:
    """The file text of ``preset`` (stable key order, so diffs read well)."""
    return json.dumps(preset.model_dump(mode="json"), indent=2, sort_keys=False, allow_nan=False) + "\n"


def differences(a: Preset, b: Preset, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """(field, value in a, value in b) for every leaf that differs (dotted field names)."""
    return _diff(a.model_dump(mode="json"), b.model_dump(mode="json"), prefix)


def _diff(x: Any, y: Any, prefix: str) -> list[tuple[str, Any, Any]]:
    if isinstance(x, dict) and isinstance(y, dict):
        out = []
        for k in dict.fromkeys([*x, *y]):
            out += _diff(x.get(k), y.get(k), f"{prefix}.{k}" if prefix else k)
        return out
    return [] if x == y else [(prefix, x, y)]
