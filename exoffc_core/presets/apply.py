"""From a preset to a session and back: the loop configuration it starts, the estimate it stores.

A preset's learned â starts adaptation only where it was learned: the same thigh and shank
lengths and the same path (by hash), and every value inside the adaptation box of the gains in
use. Anywhere else it is offered with the reasons it does not apply, never used silently.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math

import numpy as np

from exoffc_core.model.path_choice import build_path
from exoffc_core.presets.schema import (
    LearnedCompensation,
    Preset,
    PresetError,
    path_hash,
)
from exoffc_core.runtime.process import LoopConfig
from exoffc_core.safety.supervise import SafetyLimits
from exoffc_core.sim.patient import PatientModel


@dataclasses.dataclass(frozen=True)
class WarmStart:
    """Whether a preset's learned â applies to the session it opens, and why not."""

    a_hat: tuple[float, ...] | None
    """The estimate to start from (None: start from zero)."""
    problems: tuple[str, ...]
    """Why the stored estimate does not apply (empty when it does, or when there is none)."""


def warm_start(preset: Preset) -> WarmStart:
    """Check the preset's learned â against its own lengths, path and gains."""
    learned = preset.learned
    if learned is None:
        return WarmStart(None, ())
    path = build_path(preset.path, preset.thigh_length, preset.shank_length)
    problems = tuple(
        learned.matches(preset.thigh_length, preset.shank_length, path) + learned.within_bounds(preset.gains)
    )
    return WarmStart(None if problems else learned.a_hat, problems)


def loop_config(preset: Preset, use_learned: bool = True, **overrides) -> tuple[LoopConfig, WarmStart]:
    """The simulated session of ``preset`` (its patient model, or a passive leg of its lengths).

    Its safety limits become the supervisor's (``preset_safety``).
    """
    ws = warm_start(preset) if use_learned else WarmStart(None, ())
    patient = preset.simulated_patient if preset.simulated_patient is not None else PatientModel()
    leg = patient.leg_params()
    if abs(leg.thigh_length - preset.thigh_length) > 1e-6 or abs(leg.shank_length - preset.shank_length) > 1e-6:
        raise PresetError(
            f"preset {preset.patient_id}: its lengths ({preset.thigh_length}, {preset.shank_length}) m "
            "are not those of "
            f"the simulated leg ({leg.thigh_length}, {leg.shank_length}) m: give it a simulated_patient whose body "
            "has these lengths to simulate it"
        )
    config = LoopConfig(
        gains=preset.gains,
        patient=patient,
        a_hat0=ws.a_hat,
        path=preset.path,
        speed_group=preset.path.speed_group,
        torque_limit=min(preset.safety.torque_limit_Nm),
        safety=preset_safety(preset),
        progression=preset.progression,
        catch_cycles=preset.catch_cycles,
        **overrides,
    )
    return config, ws


def preset_safety(preset: Preset) -> SafetyLimits:
    """The supervisor's limits of a preset: its ranges (deg → rad) and torque limits per joint.

    The rate and velocity limits keep the supervisor's defaults; the range band (outward torque
    removed) is 5°, or a quarter of the narrower range if that is less.
    """
    s = preset.safety
    q_min = (math.radians(s.q1_range_deg[0]), math.radians(s.q2_range_deg[0]))
    q_max = (math.radians(s.q1_range_deg[1]), math.radians(s.q2_range_deg[1]))
    narrowest = min(hi - lo for lo, hi in zip(q_min, q_max))
    margin = min(SafetyLimits().rom_margin, 0.25 * narrowest)
    return SafetyLimits(torque_limit=s.torque_limit_Nm, q_min=q_min, q_max=q_max, rom_margin=margin)


def learned_now(a_hat: np.ndarray, preset: Preset, learning_time: float, final_rms_d: float) -> LearnedCompensation:
    """The compensation to store in ``preset`` from a session's current â, with its context."""
    path = build_path(preset.path, preset.thigh_length, preset.shank_length)
    rms = final_rms_d if math.isfinite(final_rms_d) else 1.0
    return LearnedCompensation(
        a_hat=tuple(float(x) for x in a_hat),
        thigh_length=preset.thigh_length,
        shank_length=preset.shank_length,
        path_id=preset.path.path_id,
        path_hash=path_hash(path),
        gains=preset.gains,
        learned_at=dt.datetime.now(dt.UTC).replace(microsecond=0),
        learning_time_s=max(0.0, float(learning_time)),
        final_rms_d_m=min(max(rms, 0.0), 1.0),
    )
