"""The sampled-data closed loop for N simulated legs at once, N a leading array axis.

Per tick, for all legs together and in the single-leg loop's order (``runtime.loop.ControlLoop.step``):
sensors (ideal encoders) → q̇ estimate (``BatchVelocity``) → the supervised law step (``batch.step``: the
control law, the safety supervisor's core on its command, â's step where it allows it, for each leg the
single-leg loop's compiled ``supervised_step``) → plant (``batch_plant.plant_period``: the patient's
torque, then RK4, ``substeps`` per period). There is no Python loop over legs in a tick (the step and the
plant run in ``batch.kernels``' compiled loops over legs); what is per leg (building each path, the
global projection of the start pose) is done once, when the ``LegBatch`` is built.

Scope: what ``build_loop(LoopConfig(...))`` runs for a simulated leg with no command during the run: mode
"adaptive", compensation 1, armed from the start with the arming ramp done; the field's level 1, or with
``progression`` each leg's own, stepped after each of its cycles by the single-leg loop's rule
(``control.progression``) and ramped over ``ramp_seconds`` as the single-leg loop ramps it (progressive assistance
turned on at the first tick); a leg whose fault latches has its progression paused and its level back at 1, as the
single-leg loop returns to the clinician's level (``hold_faulted``). The simulated patient is modelled whole
(effort, gait clock, impairments, passive damping) except its noise: torque and sensor noise and encoder
quantization are refused. Legs may differ in every parameter of their ``PatientModel`` (body,
lengths, effort) and in start pose; each gets the path built for its own (l1, l2), legs of
equal lengths sharing one. Gains and safety limits are shared by the batch.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence

import numpy as np

from exoffc_core.batch.metrics import BatchCycles, CycleAccumulator
from exoffc_core.batch.path import BatchPaths
from exoffc_core.batch.plant import BatchPatient, BatchVelocity, plant_period
from exoffc_core.batch.step import supervised_step_batch
from exoffc_core.control.gains import FieldGains, check_sampled, check_timing
from exoffc_core.control.law import adaptation_held
from exoffc_core.control.progression import Progression, ProgressionSettings
from exoffc_core.control.ramp import level_rate, level_step
from exoffc_core.errors import InvalidParameter
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.leg_model import parameter_vector
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.safety.supervise import ARM_RAMP_S, LATCHING, REPORTED, SafetyLimits, SupervisorState
from exoffc_core.sim.patient import PatientModel

DEFAULT_Q0 = (2.9670597283903604, 0.4363323129985824)
"""(170°, 25°) [rad], the start pose of ``LoopConfig``."""
_LIMIT_BITS = int(functools.reduce(lambda a, b: a | b, REPORTED | LATCHING))


@functools.lru_cache(maxsize=1024)
def path_for(choice: PathChoice, l1: float, l2: float) -> GaitPath:
    """The path of ``choice`` for a leg l1, l2 [m], built once per process (``build_path`` takes 40–170 ms; legs of
    equal lengths share one, and a sweep's worker keeps the paths of its chunks for the next gain set)."""
    return build_path(choice, l1, l2)


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class LegBatch:
    """A frozen description of N simulated legs under one gain set and one set of safety limits.

    Args:
        patients: One ``PatientModel`` per leg (its ``anthropometry`` gives the leg; None: Table 1).
        q0: Start poses [rad], shape (N, 2) (default: (170°, 25°) for every leg).
        gains: The gain set of every leg (sampled study).
        safety: Safety limits of every leg (default: ``SafetyLimits()``, 100 N·m per joint).
        path: Which desired path, built per leg for its (l1, l2).
        rate_hz: Control rate [Hz].
        substeps: RK4 substeps of the plant per control period.
        velocity_cutoff_hz: Cutoff of the q̇ estimator [Hz].
        max_phase_step: Bound on the phase step per sample [m] (``AdaptiveFFC``).
        progression: Progressive assistance for every leg from the first tick (None: the field's level stays 1).
            Its floor must not hold adaptation (the gains' ``freeze_below_assistance``): the batch adapts every leg.
        ramp_seconds: [s] a step of the field's level takes (``ControlLoop``'s ``ramp_seconds``).
    """

    patients: tuple[PatientModel, ...]
    q0: np.ndarray | None = None
    gains: FieldGains = dataclasses.field(default_factory=FieldGains)
    safety: SafetyLimits = dataclasses.field(default_factory=SafetyLimits)
    path: PathChoice = dataclasses.field(default_factory=PathChoice)
    rate_hz: float = 1000.0
    substeps: int = 4
    velocity_cutoff_hz: float = 200.0
    max_phase_step: float = 0.01
    progression: ProgressionSettings | None = None
    ramp_seconds: float = 1.0
    # Derived in __post_init__ (not arguments; eq and repr are off, so they never compare).
    theta: np.ndarray = dataclasses.field(init=False)
    """True parameters a per leg, shape (N, 8)."""
    l1: np.ndarray = dataclasses.field(init=False)
    """Thigh lengths [m], shape (N,)."""
    l2: np.ndarray = dataclasses.field(init=False)
    """Shank lengths [m], shape (N,)."""
    s0: np.ndarray = dataclasses.field(init=False)
    """σ of each start pose's projection [m], shape (N,)."""
    paths: BatchPaths = dataclasses.field(init=False)
    patient: BatchPatient = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        patients = tuple(self.patients)
        if not patients or not all(isinstance(p, PatientModel) for p in patients):
            raise InvalidParameter(f"patients must be a non-empty sequence of PatientModel, got {self.patients!r}")
        for i, p in enumerate(patients):
            unsupported = [n for n in ("torque_noise", "sensor_noise") if getattr(p, n) > 0.0]
            if p.encoder_counts is not None:
                unsupported.append("encoder_counts")
            if unsupported:
                raise InvalidParameter(
                    f"patient {i}: {', '.join(unsupported)} not supported by the batched loop yet "
                    "(noise-free patients only); set them to 0/None or use the single-leg loop"
                )
        n = len(patients)
        q0 = np.tile(DEFAULT_Q0, (n, 1)) if self.q0 is None else np.array(self.q0, dtype=float)
        if q0.shape != (n, 2) or not np.all(np.isfinite(q0)):
            raise InvalidParameter(f"q0 must be finite joint angles [rad] of shape ({n}, 2), got shape {q0.shape}")
        if not (self.substeps >= 1 and isinstance(self.substeps, int)):
            raise InvalidParameter(f"substeps must be an integer ≥ 1, got {self.substeps!r}")
        check_sampled(self.gains, self.rate_hz)
        if self.progression is not None:
            held = adaptation_held(self.gains, self.progression.floor, 1.0)
            if held is not None:
                raise InvalidParameter(
                    f"progression floor {self.progression.floor:g}: at it {held}; the batched loop adapts every "
                    "leg (raise the floor to the gains' freeze level)"
                )
        if not self.ramp_seconds > 0.0:
            raise InvalidParameter(f"ramp_seconds must be > 0 s, got {self.ramp_seconds!r}")
        params = [p.leg_params() for p in patients]
        paths = [path_for(self.path, lp.thigh_length, lp.shank_length) for lp in params]
        l1 = np.array([lp.thigh_length for lp in params])
        l2 = np.array([lp.shank_length for lp in params])
        foot = np.stack(
            [l1 * np.sin(q0[:, 0]) + l2 * np.sin(q0.sum(1)), l1 * np.cos(q0[:, 0]) + l2 * np.cos(q0.sum(1))], 1
        )
        start = [pa.project(f) for pa, f in zip(paths, foot)]  # the controller's and the patient's start
        theta = np.array([parameter_vector(lp) for lp in params])
        derived = {"patients": patients, "q0": q0, "theta": theta, "l1": l1, "l2": l2,
                   "s0": np.array([pr.s for pr in start])}  # fmt: skip
        for name, v in derived.items():
            if isinstance(v, np.ndarray):
                v.setflags(write=False)
            object.__setattr__(self, name, v)
        for leg_path in paths:  # one PathChoice, one reference for every leg (its highest cadence per leg's lengths)
            check_timing(self.gains, leg_path)
        object.__setattr__(self, "paths", BatchPaths(paths))
        # build_loop's patient clock: one cycle per L / c where the model gives no cycle time.
        cycle = np.array([self.gains.cycle_time(pa.length) for pa in paths])
        object.__setattr__(
            self, "patient", BatchPatient(patients, paths, theta, l1, np.array([pr.phase for pr in start]), cycle)
        )

    def __len__(self) -> int:
        return len(self.patients)

    def __repr__(self) -> str:
        return (
            f"LegBatch(N={len(self)}, paths={len({id(p) for p in self.paths.paths})}, gains={self.gains.name!r}, "
            f"torque_limit={self.safety.torque_limit}, rate_hz={self.rate_hz:g}, substeps={self.substeps})"
        )

    @property
    def period(self) -> float:
        """T [s]."""
        return 1.0 / self.rate_hz

    @property
    def q_start(self) -> np.ndarray:
        """Start poses [rad], shape (N, 2): ``q0`` with its default filled in."""
        assert self.q0 is not None, "__post_init__ fills q0 in"
        return self.q0

    def select(self, legs: Sequence[int]) -> LegBatch:
        """The batch of a subset of these legs (same gains, limits and path choice)."""
        idx = [int(i) for i in legs]
        return dataclasses.replace(self, patients=tuple(self.patients[i] for i in idx), q0=self.q_start[idx])


@dataclasses.dataclass(frozen=True, eq=False)
class BatchResult:
    """Per-tick samples (every ``record_every``-th tick) and per-leg summaries of a batched run."""

    t: np.ndarray
    """Loop time of each recorded tick [s], shape (K,)."""
    q: np.ndarray
    """Joint angles the controller saw [rad], shape (K, N, 2)."""
    tau: np.ndarray
    """Torque sent to the plant [N·m], shape (K, N, 2)."""
    d: np.ndarray
    """Signed distance to the path [m], shape (K, N) (NaN on ticks without controller output)."""
    a_hat: np.ndarray
    """Estimate â after the tick's update, shape (K, N, 8)."""
    rms_abs_d: np.ndarray
    """RMS of d over the summary window [m], shape (N,)."""
    peak_tau: np.ndarray
    """max |τ_j| sent over the run [N·m], shape (N, 2)."""
    faults_seen: np.ndarray
    """OR of the supervisor's Fault bits over the run, shape (N,) int."""
    latched: np.ndarray
    """Fault bits latched at the end (the leg got zero torque from then), shape (N,) int."""
    saturated_ticks: np.ndarray
    """Ticks where a limit changed the torque (adaptation held), shape (N,) int."""
    cycles: BatchCycles
    """Per completed gait cycle (``metrics.CycleTracker``'s cycles and figures), arrays (N, C), NaN-padded."""
    field_level: np.ndarray
    """The field's level at the end [0, 1], shape (N,)."""
    steps: tuple[tuple[dict, ...], ...]
    """Per leg, progressive assistance's steps (``control.progression.Step.event``), in order (empty without it)."""

    @property
    def limit_hit(self) -> np.ndarray:
        """True for legs where a safety limit engaged (torque, rate, range band) or a fault latched, shape (N,)."""
        return (self.faults_seen & _LIMIT_BITS) != 0


def run_batch(
    batch: LegBatch,
    duration: float,
    record_every: int = 1,
    window: float | None = None,
    progress: Callable[[int], None] | None = None,
    progress_every: int = 1000,
) -> BatchResult:
    """Run every leg of ``batch`` for ``duration`` [s] of loop time, tick by tick.

    Args:
        batch: The legs.
        duration: Loop time [s] (``round(duration · rate)`` ticks, as ``ControlLoop.run_for``).
        record_every: Keep the samples of every this-many ticks (1: all; 13 floats, 104 bytes, per leg and tick).
        window: ``rms_abs_d`` covers the last ``window`` [s] (None: the whole run).
        progress: Called with the ticks done since its last call, every ``progress_every`` ticks and at the end.
        progress_every: Ticks between ``progress`` calls.

    Returns:
        The recorded samples and the per-leg summaries.
    """
    if not (isinstance(record_every, int) and record_every >= 1):
        raise InvalidParameter(f"record_every must be an integer ≥ 1, got {record_every!r}")
    if window is not None and not (window > 0.0):
        raise InvalidParameter(f"window must be a time > 0 s (or None: the whole run), got {window!r}")
    T, n = batch.period, len(batch)
    ticks = round(duration * batch.rate_hz)
    limits = batch.safety
    L = batch.paths.length
    q, qd_true = batch.q_start.copy(), np.zeros((n, 2))
    s, a_hat = batch.s0.copy(), np.zeros((n, 8))
    velocity = BatchVelocity(n, T, batch.velocity_cutoff_hz)
    state = SupervisorState(armed=np.ones(n, bool), arm_time=np.full(n, -ARM_RAMP_S), last_tau=np.zeros((n, 2)))

    n_rec = (ticks + record_every - 1) // record_every
    rec_q, rec_tau = np.empty((n_rec, n, 2)), np.empty((n_rec, n, 2))
    rec_d, rec_a = np.empty((n_rec, n)), np.empty((n_rec, n, 8))
    window_from = 0 if window is None else max(0, ticks - round(window * batch.rate_hz))
    sum_d2, count = np.zeros(n), np.zeros(n)
    peak_tau, faults_seen, saturated_ticks = np.zeros((n, 2)), np.zeros(n, np.int64), np.zeros(n, np.int64)
    s_unwrapped, s_prev = np.full(n, np.nan), np.zeros(n)
    cycles = CycleAccumulator(n, L, batch.gains.tunnel_half_width, batch.theta)
    tau_p = np.zeros((n, 2))  # the patient's torque over the last period (what the plant reports)
    patient = batch.patient.fresh()  # the clocks this run advances
    level, target, rate = np.ones(n), np.ones(n), np.zeros(n)
    schedules = [Progression(batch.progression, 1.0) for _ in range(n)] if batch.progression is not None else []
    if schedules:  # on at the first tick, as StartProgression: a ceiling below 1 is ramped to (progression_loop)
        target = np.array([p.level for p in schedules])
        rate = np.asarray(level_rate(level, target, batch.ramp_seconds))

    held = np.zeros(n, dtype=bool)  # legs whose progression a fault paused
    for k in range(ticks):
        if progress is not None and k and k % progress_every == 0:
            progress(progress_every)
        t = k * T
        q_meas = q  # ideal encoders
        qd = velocity.update(q_meas)
        ok = np.asarray(state.armed) & (np.asarray(state.latched) == 0)  # the law's own judgement of the state follows
        if schedules:  # the levels move first, as ``AdaptiveFFC.begin_sample``'s ramps do
            level = level_step(level, target, rate, T)
        # Every leg is served at tick 0 (armed, finite start pose): it starts from its global projection.
        verdict, d = supervised_step_batch(q_meas, qd, ok, s, a_hat, batch.l1, batch.l2, batch.paths, batch.gains,
                                           k == 0, t, state, limits, T, batch.max_phase_step,
                                           field_scale=level)  # fmt: skip
        state = verdict.state
        s_new = s
        tau = np.asarray(verdict.tau)

        step = np.mod(s_new - s_prev + 0.5 * L, L) - 0.5 * L
        s_unwrapped = np.where(ok, np.where(np.isnan(s_unwrapped), s_new, s_unwrapped + step), s_unwrapped)
        s_prev = np.where(ok, s_new, s_prev)
        finished, index = cycles.update(ok, t, T, s_unwrapped, d, tau, qd, tau_p, a_hat, level)
        for i, c in zip(finished.tolist(), index.tolist()) if schedules else ():
            step = schedules[i].after_cycle(cycles.figures(i, c))
            if step is not None:  # ramped as ``ControlLoop`` ramps a step (``runtime.progression_loop``)
                target[i], rate[i] = step.level, level_rate(level[i], step.level, batch.ramp_seconds)

        if schedules:
            hold_faulted(schedules, np.asarray(state.latched), held, level, target, rate)
        faults = np.asarray(verdict.faults)
        faults_seen |= faults
        saturated_ticks += np.asarray(verdict.saturated)
        peak_tau = np.maximum(peak_tau, np.abs(tau))
        if k >= window_from:
            sum_d2 += np.where(ok, d * d, 0.0)
            count += ok
        if k % record_every == 0:
            j = k // record_every
            rec_q[j], rec_tau[j], rec_d[j], rec_a[j] = q_meas, tau, d, a_hat

        # The plant: patient torque at the period's start (held), then RK4 substeps.
        q, qd_true, tau_p = plant_period(patient, t, q, qd_true, tau, T, batch.substeps)

    if progress is not None and ticks:
        progress(ticks - (ticks - 1) // progress_every * progress_every)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(sum_d2 / count)
    return BatchResult(
        t=np.arange(0, ticks, record_every) * T, q=rec_q, tau=rec_tau, d=rec_d, a_hat=rec_a, rms_abs_d=rms,
        peak_tau=peak_tau, faults_seen=faults_seen, latched=np.asarray(state.latched).copy(),
        saturated_ticks=saturated_ticks, cycles=cycles.result(), field_level=level.copy(),
        steps=tuple(tuple(e.event() for e in p.steps) for p in schedules) if schedules else ((),) * n,
    )  # fmt: skip


def hold_faulted(schedules: list[Progression], latched: np.ndarray, held: np.ndarray, level: np.ndarray,
                 target: np.ndarray, rate: np.ndarray) -> None:  # fmt: skip
    """Legs whose fault has just latched (``latched`` ≠ 0, not yet ``held``): their progression pauses and their field
    level returns to the clinician's, 1 in a study (``Progression.hold_for_fault``, as the single-leg loop's
    ``progression_loop.on_fault``); the arrays change in place. A Python loop over the newly faulted legs only."""
    for i in np.flatnonzero((latched != 0) & ~held).tolist():
        schedules[i].hold_for_fault(1.0)
        level[i] = target[i] = 1.0
        rate[i] = 0.0
        held[i] = True
