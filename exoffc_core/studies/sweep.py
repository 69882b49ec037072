"""A population study: every patient of a ``PopulationSpec`` under every gain set of a grid.

``SweepSpec`` is the whole study (population, gain sets, duration, limits); it is plain data, so
the same study runs on the local cores or on a Dask cluster (``sweep_runner``) and gives the
same rows. The work is cut into ``Chunk`` s of up to ``chunk_size`` patients under one gain set;
``run_chunk`` runs one through the batched loop (``batch_loop.run_batch``) and returns its rows.

Per (patient, gain set) a row: the patient's columns (``VirtualPatient.row``), the gain set, and

* ``rms_abs_d_mm``: RMS |d| over the last ``window`` seconds (after convergence) [mm];
* ``settle_time_s``: start time of the first gait cycle from which every completed cycle has RMS
  |d| ≤ the settle threshold: (1 + ``settle_tolerance``) × this run's converged RMS |d| (default
  20 % above it), or ``settle_threshold`` [m] if given; NaN if the last cycle is above it or a
  fault latched;
* ``in_tunnel_pct``: share of the window's cycles' ticks with |d| ≤ D_t [%];
* ``peak_tau_hip_Nm``, ``peak_tau_knee_Nm``: max |τ| sent over the run;
* ``assistance_ratio``: the robot's share of the positive joint work over the window's cycles;
* ``limit_hit``: a safety limit engaged (torque, rate, range band) or a fault latched, with the
  fault names in ``faults`` and ``latched``, and ``limited_pct``, the share of ticks where a limit
  changed the torque (a rate limit at the first tick, from zero torque, is typical); and
  ``cycles``, ``a_hat_error`` (‖â − a‖ at the end).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from exoffc_core.batch.loop import LegBatch, path_for, run_batch
from exoffc_core.control.gains import FieldGains, check_sampled, check_timing, cycles_per_second
from exoffc_core.control.law import adaptation_held
from exoffc_core.control.progression import ProgressionSettings
from exoffc_core.errors import GainSetNotAllowed, InvalidParameter
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.safety.supervise import SafetyLimits, fault_names
from exoffc_core.studies.population import PopulationSpec, sample_population

VARIABLE_GAINS = {
    "K_ft": "tangential_push",
    "K_dt": "tangential_damping",
    "K_dn": "normal_damping",
    "D_t": "tunnel_half_width",
    "D_n": "normal_scale",
    "n": "normal_exponent",
    "cadence": "cadence",
    "forgetting": "adaptation",
}
"""The gains a grid may vary, by their paper names (SI units: N, N·s/m, m; the cadence, natural timing, in steps/min
as clinicians give it; ``forgetting``, Γ, the forgetting rate ρ [1/s] of the gravity estimates a5–a8)."""
VARIABLE_SCHEDULE = {
    "progression": None,
    "progression_floor": "floor",
    "progression_step": "step",
    "progression_rms": "rms_target",
}
"""Progressive assistance as a grid axis: ``progression`` 0 (off) or 1 (on, the base settings), and the
``ProgressionSettings`` fields a grid may vary (fractions of the field's level; the RMS target [m]); a value of any of
these turns it on."""


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class GainSet(_Strict):
    """One gain set of the study, with the label its rows and summary carry, and its assistance schedule."""

    label: str = Field(min_length=1, max_length=120)
    gains: FieldGains
    progression: ProgressionSettings | None = None
    """Progressive assistance from the first tick (``batch.loop``), or None: the field's level stays 1."""


def _gain_value(name: str, value: float) -> float | int:
    # A grid value in the field's units: n a whole number, the cadence from steps/min to gait cycles per second.
    if name == "n":
        return int(value)
    return cycles_per_second(float(value)) if name == "cadence" else float(value)


def _row_value(name: str, gains: FieldGains) -> float | int:
    # A gain as its row gives it: in the grid's units (the cadence in steps/min, NaN at constant speed).
    if name == "cadence":
        return math.nan if gains.steps_per_min is None else gains.steps_per_min
    if name == "forgetting":
        return gains.adaptation.gravity_forgetting
    return getattr(gains, VARIABLE_GAINS[name])


def gain_grid(base: FieldGains, vary: Mapping[str, Sequence[float]], label: str = "",
              progression: ProgressionSettings | None = None) -> tuple[GainSet, ...]:  # fmt: skip
    """The Cartesian product of ``vary`` (paper gain names and ``VARIABLE_SCHEDULE``'s → values) over ``base``, each
    checked for 1 kHz; ``progression``: the schedule's base settings (default ``ProgressionSettings()``).

    Raises:
        InvalidParameter: an unknown name, an empty list, or a combination the discrete-time check (or the
            schedule's own checks) refuses.
    """
    unknown = sorted(set(vary) - set(VARIABLE_GAINS) - set(VARIABLE_SCHEDULE))
    if unknown:
        takes = sorted(VARIABLE_GAINS) + list(VARIABLE_SCHEDULE)
        raise InvalidParameter(f"cannot vary {unknown}: the grid takes {takes}")
    if any(len(v) == 0 for v in vary.values()):
        raise InvalidParameter("every varied gain needs at least one value")
    if any(float(v) not in (0.0, 1.0) for v in vary.get("progression", ())):
        raise InvalidParameter(f"progression takes 0 (off) or 1 (on), got {list(vary['progression'])}")
    schedule_base = progression if progression is not None else ProgressionSettings()
    names = list(vary)
    out: list[GainSet] = []
    for values in itertools.product(*(vary[k] for k in names)):
        point = dict(zip(names, values))
        try:
            change: dict[str, object] = {}
            for k, v in point.items():
                if k in VARIABLE_GAINS:
                    change[VARIABLE_GAINS[k]] = (
                        base.adaptation.with_gravity_forgetting(float(v)) if k == "forgetting" else _gain_value(k, v)
                    )
            gains = base.replace(**change)
            fields = {VARIABLE_SCHEDULE[k]: float(v) for k, v in point.items() if VARIABLE_SCHEDULE.get(k)}
            on = point.get("progression", 1.0 if fields else 0.0) == 1.0
            schedule = ProgressionSettings.model_validate({**schedule_base.model_dump(), **fields}) if on else None
        except ValidationError as exc:  # pydantic's message names the field
            raise InvalidParameter(f"gain set {point}: {exc}") from None
        # Off, the schedule's values name the same run: it appears once, without them.
        varied = ", ".join(f"{k}={v:g}" for k, v in point.items() if on or VARIABLE_SCHEDULE.get(k) is None)
        prefix = label or base.name
        name = f"{prefix}: {varied}" if varied else prefix
        if all(g.label != name for g in out):
            out.append(GainSet(label=name, gains=gains, progression=schedule))
    return tuple(out)


class SweepSpec(_Strict):
    """A whole study: who, under which gains, for how long, within which limits."""

    population: PopulationSpec = Field(default_factory=PopulationSpec)
    gain_sets: tuple[GainSet, ...] = Field(min_length=1)
    duration: float = Field(30.0, gt=0.0, le=3600.0, description="loop time per run [s]")
    window: float = Field(10.0, gt=0.0, description="the last this-many seconds count as converged [s]")
    settle_tolerance: float = Field(0.2, gt=0.0, le=10.0, description="settled: within this fraction above converged")
    settle_threshold: float | None = Field(None, gt=0.0, le=0.5, description="[m] absolute (None: use the tolerance)")
    safety: SafetyLimits = Field(default_factory=SafetyLimits)
    path: PathChoice = Field(default_factory=PathChoice)
    rate_hz: float = Field(1000.0, ge=100.0, le=10000.0, description="control rate [Hz]")
    chunk_size: int = Field(250, ge=1, le=100_000, description="patients per chunk of work")

    @model_validator(mode="after")
    def _check(self) -> SweepSpec:
        if self.window > self.duration:
            raise ValueError(f"window ({self.window} s) must not exceed the duration ({self.duration} s)")
        labels = [g.label for g in self.gain_sets]
        if len(set(labels)) != len(labels):
            raise ValueError(f"gain set labels must be unique, got {labels}")
        for g in self.gain_sets:
            check_sampled(g.gains, self.rate_hz)
            if g.progression is not None:
                held = adaptation_held(g.gains, g.progression.floor, 1.0)
                if held is not None:
                    raise ValueError(f"gain set {g.label!r}: at its progression floor {g.progression.floor:g} {held}; "
                                     "the batched loop adapts every leg")  # fmt: skip
        return self

    def chunks(self) -> list[Chunk]:
        """The work: per block of ``chunk_size`` patients, one chunk per gain set (a block's paths are reused)."""
        n = self.population.size
        return [Chunk(g, start, min(n, start + self.chunk_size))
                for start in range(0, n, self.chunk_size) for g in range(len(self.gain_sets))]  # fmt: skip

    @property
    def leg_steps(self) -> int:
        """Control ticks of the whole study, all legs and gain sets."""
        return self.population.size * len(self.gain_sets) * round(self.duration * self.rate_hz)


@dataclasses.dataclass(frozen=True)
class Chunk:
    """Patients [start, stop) of the population under gain set ``gain_index``."""

    gain_index: int
    start: int
    stop: int

    @property
    def size(self) -> int:
        return self.stop - self.start


def _schedule_row(progression: ProgressionSettings | None) -> dict[str, object]:
    # The schedule as its rows give it (NaN for its settings when off).
    return {"progression": progression is not None, **{
        k: getattr(progression, field) if progression is not None else math.nan
        for k, field in VARIABLE_SCHEDULE.items() if field is not None}}  # fmt: skip


def settle_time(t_start: np.ndarray, rms: np.ndarray, threshold: float) -> float:
    """Start [s] of the first cycle from which every completed cycle's RMS |d| ≤ ``threshold`` (NaN: never)."""
    done = ~np.isnan(rms)
    t_start, rms = t_start[done], rms[done]
    if rms.size == 0 or rms[-1] > threshold:
        return math.nan
    above = np.flatnonzero(rms > threshold)
    return float(t_start[0] if above.size == 0 else t_start[above[-1] + 1])


PROGRESS_EVERY_S = 1.0
"""Loop time [s] between a chunk's progress reports."""


def check_timings(spec: SweepSpec) -> None:
    """Refuse (``GainSetNotAllowed``) a gain set whose timing some patient's path was not made for, before anything
    runs (``control.gains.check_timing``). The first patient's path says whether the reference limits the timing at
    all (the whole step does: natural timing only, up to a highest cadence that falls with leg length); if it does,
    the path of every leg length in the population is built (once per process, ``batch.path_for``) and the least
    highest cadence decides."""
    legs = [p.model.leg_params() for p in sample_population(spec.population)]
    lengths = sorted({(lp.thigh_length, lp.shank_length) for lp in legs})
    probe = path_for(spec.path, *lengths[0])
    if not probe.natural_timing_only and probe.highest_cadence is None:
        return
    paths = [path_for(spec.path, l1, l2) for l1, l2 in lengths]
    least = min(paths, key=lambda pa: math.inf if pa.highest_cadence is None else pa.highest_cadence)
    for g in spec.gain_sets:
        try:
            check_timing(g.gains, least)
        except GainSetNotAllowed as exc:
            raise GainSetNotAllowed(f"gain set {g.label!r}, on the path of a leg of {least.l1:.3f} + {least.l2:.3f} m "
                                    f"(the population's lowest highest cadence): {exc}") from None  # fmt: skip


def run_chunk(spec: SweepSpec, chunk: Chunk, progress: Callable[[int], None] | None = None) -> list[dict[str, object]]:
    """Rows of one chunk (plain, picklable: the local pool and Dask workers call this).

    ``progress`` is called with the leg-steps done since its last call, every ``PROGRESS_EVERY_S`` of loop time.
    """
    gain_set = spec.gain_sets[chunk.gain_index]
    patients = sample_population(spec.population, range(chunk.start, chunk.stop))
    batch = LegBatch(
        patients=tuple(p.model for p in patients), q0=np.array([p.q0 for p in patients]), gains=gain_set.gains,
        safety=spec.safety, path=spec.path, rate_hz=spec.rate_hz, progression=gain_set.progression,
    )  # fmt: skip
    ticks = round(spec.duration * spec.rate_hz)
    every = max(1, round(PROGRESS_EVERY_S * spec.rate_hz))
    report = None if progress is None else (lambda k: progress(k * chunk.size))
    result = run_batch(batch, spec.duration, record_every=ticks, window=spec.window, progress=report,
                       progress_every=every)  # fmt: skip
    cyc = result.cycles
    in_window = cyc.t_start >= spec.duration - spec.window - 1e-9
    converged = result.rms_abs_d
    threshold = (np.full(len(patients), spec.settle_threshold) if spec.settle_threshold is not None
                 else (1.0 + spec.settle_tolerance) * converged)  # fmt: skip
    rows: list[dict[str, object]] = []
    for i, p in enumerate(patients):
        w = in_window[i] & ~np.isnan(cyc.rms_abs_d[i])
        weights = cyc.duration[i][w]
        robot = float(np.sum(cyc.robot_positive_work[i][w]))
        total = robot + float(np.sum(cyc.patient_positive_work[i][w]))
        done = ~np.isnan(cyc.rms_abs_d[i])
        latched = int(result.latched[i])
        rows.append({
            **p.row(),
            "gain_set": gain_set.label,
            **{k: _row_value(k, gain_set.gains) for k in VARIABLE_GAINS},
            "rms_abs_d_mm": float(result.rms_abs_d[i]) * 1e3,
            "settle_time_s": math.nan if latched else settle_time(cyc.t_start[i], cyc.rms_abs_d[i], threshold[i]),
            "in_tunnel_pct": (float(np.sum(cyc.fraction_in_tunnel[i][w] * weights) / np.sum(weights)) * 100.0
                              if weights.size else math.nan),
            "peak_tau_hip_Nm": float(result.peak_tau[i, 0]),
            "peak_tau_knee_Nm": float(result.peak_tau[i, 1]),
            "assistance_ratio": robot / total if total > 0.0 else math.nan,
            "limit_hit": bool(result.limit_hit[i]),
            "limited_pct": 100.0 * float(result.saturated_ticks[i]) / ticks,
            "faults": fault_names(int(result.faults_seen[i])),
            "latched": fault_names(latched),
            "cycles": int(np.sum(done)),
            "a_hat_error": float(cyc.a_hat_error[i][done][-1]) if done.any() else math.nan,
            **_schedule_row(gain_set.progression),
            "field_level_pct": 100.0 * float(result.field_level[i]),
            "field_level_window_pct": (100.0 * float(np.sum(cyc.field_level[i][w] * weights) / np.sum(weights))
                                       if weights.size else math.nan),
            "progression_steps": len(result.steps[i]),
            "robot_work_J": robot / int(np.sum(w)) if np.any(w) else math.nan,
        })  # fmt: skip
    return rows
