"""The batched closed loop against the single-leg loop, leg by leg.

The reference is what ``build_loop(LoopConfig(...))`` builds for a simulated leg: ``ControlLoop``
driving ``SimulatedLeg`` with ``AdaptiveFFC``, run with ``run_for`` on a fake clock. Twenty random
legs (de Leva bodies of three statures, random masses and exoskeleton links, random start
poses; half the patients passive, half walking with random effort and impairments), under low
safety limits so that TORQUE_LIMIT and RATE_LIMIT engage; one leg starts past its hip range
(ROM_PAST latches and it falls at zero torque), two with the knee nearly straight.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from exoffc_core.batch.loop import LegBatch, run_batch
from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import FieldGains
from exoffc_core.control.progression import ProgressionSettings
from exoffc_core.errors import GainSetNotAllowed, InvalidParameter
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.loop import ControlLoop
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.safety.supervise import Fault, SafetyLimits
from exoffc_core.sim.patient import PatientModel
from exoffc_core.sim.simulated_leg import SimulatedLeg

N_LEGS = 20
SECONDS = 1.0
LIMITS = SafetyLimits(torque_limit=(60.0, 30.0), torque_rate_limit=(5000.0, 2000.0))
PAST_RANGE = 7
"""The leg started at q1 = 99° < q_min = 100°."""
NEAR_STRAIGHT = [11, 15]
"""Legs started with the knee at 4° and 2°: β between 0 and 1, β = 0, the knee guard and the ROM band."""
BODIES = ((1.62, "female"), (1.78, "male"), (1.90, "male"))
"""Statures × sex (the leg lengths): three paths to build, shared by the legs of each."""


def random_batch(seed: int = 7) -> LegBatch:
    rng = np.random.default_rng(seed)
    patients = [PatientModel()]  # the Table 1 leg
    for i in range(1, N_LEGS):
        height, sex = BODIES[i % len(BODIES)]
        body = Anthropometry(
            body_mass=float(rng.uniform(50.0, 110.0)), height=height, sex=sex,
            exo_thigh_mass=float(rng.uniform(0.0, 3.0)), exo_shank_mass=float(rng.uniform(0.0, 2.0)),
        )  # fmt: skip
        active = (
            {}
            if i % 2
            else {  # every other patient walks along, some of them impaired
                "effort": float(rng.uniform(0.2, 1.0)),
                "knee_flexion_strength": float(rng.choice([1.0, 0.4])),
                "spasticity": (0.0, float(rng.choice([0.0, 3.0]))),
                "tremor_amplitude": float(rng.choice([0.0, 1.0])),
            }
        )
        patients.append(PatientModel(anthropometry=body, passive_damping=float(rng.choice([0.0, 0.0, 1.0])), **active))
    q0 = np.radians(np.column_stack([rng.uniform(165.0, 185.0, N_LEGS), rng.uniform(20.0, 40.0, N_LEGS)]))
    q0[PAST_RANGE] = np.radians([99.0, 30.0])
    q0[NEAR_STRAIGHT] = np.radians([[180.0, 4.0], [175.0, 2.0]])  # singularity fade, knee guard, ROM band
    return LegBatch(tuple(patients), q0=q0, safety=LIMITS)


@pytest.fixture(scope="module")
def batch() -> LegBatch:
    return random_batch()


@pytest.fixture(scope="module")
def batch_result(batch):
    return run_batch(batch, SECONDS)


def single_leg_history(batch: LegBatch, i: int, seconds: float) -> np.ndarray:
    """Leg i alone in the single-leg loop, built as ``build_loop`` builds a simulated session (its path shared)."""
    path = batch.paths.paths[i]
    plant = SimulatedLeg(path, batch.patients[i], batch.rate_hz, batch.q0[i],
                         default_cycle_time=batch.gains.cycle_time(path.length))  # fmt: skip
    ctrl = AdaptiveFFC(path, gains=batch.gains, true_theta=plant.theta)
    loop = ControlLoop(plant, ctrl, rate_hz=batch.rate_hz, clock=FakeClock(), safety_limits=batch.safety)
    loop.run_for(seconds)
    return loop.history()


def assert_leg_equal(result, i: int, history: np.ndarray, tol_q: float = 1e-9) -> dict[str, float]:
    errs = {}
    for name, got in (
        ("q", result.q[:, i]),
        ("tau", result.tau[:, i]),
        ("d", result.d[:, i]),
        ("a_hat", result.a_hat[:, i]),
    ):
        ref = column(history, name)
        assert got.shape == ref.shape, name
        np.testing.assert_array_equal(np.isnan(got), np.isnan(ref), err_msg=f"leg {i} {name}: NaN pattern")
        errs[name] = float(np.nanmax(np.abs(got - ref))) if np.any(np.isfinite(ref)) else 0.0
    assert errs["q"] <= tol_q, (i, errs)
    assert errs["d"] <= 1e-9, (i, errs)
    assert errs["tau"] <= 1e-6 and errs["a_hat"] <= 1e-6, (i, errs)
    faults = np.bitwise_or.reduce(column(history, "faults").astype(np.int64))
    assert int(result.faults_seen[i]) == int(faults), (i, faults)
    assert int(result.latched[i]) == int(column(history, "latched")[-1])
    np.testing.assert_allclose(result.peak_tau[i], np.max(np.abs(column(history, "tau")), axis=0), rtol=0, atol=1e-6)
    return errs


@pytest.mark.slow
def test_batch_equals_single_leg_loop_on_twenty_random_legs(batch, batch_result):
    worst = {}
    for i in range(N_LEGS):
        errs = assert_leg_equal(batch_result, i, single_leg_history(batch, i, SECONDS))
        worst = {k: max(worst.get(k, 0.0), v) for k, v in errs.items()}
    print(f"\nmax |batch − single| over {N_LEGS} legs, {SECONDS} s: {worst}")
    hit = batch_result.faults_seen
    assert np.all(batch_result.limit_hit)
    assert np.count_nonzero(hit & Fault.TORQUE_LIMIT) >= 3  # the limits did engage, on several legs
    assert np.all(np.delete(hit, PAST_RANGE) & Fault.RATE_LIMIT)
    assert batch_result.latched[PAST_RANGE] & Fault.ROM_PAST
    assert np.count_nonzero(batch_result.latched) == 1
    assert hit[NEAR_STRAIGHT[1]] & Fault.ROM_NEAR


def test_natural_timing_runs_the_same_in_both_loops(batch):
    """Natural timing (the speed profile c(σ), its slope in Y) on legs of four path lengths, walking and
    passive, limits engaging: the batch leg by leg as the single-leg loop."""
    natural = dataclasses.replace(batch.select([0, 1, 2, 4, 9, 11]), gains=FieldGains.natural())
    assert len({id(p) for p in natural.paths.paths}) >= 3
    result = run_batch(natural, SECONDS)
    for i in range(len(natural)):
        assert_leg_equal(result, i, single_leg_history(natural, i, SECONDS))
    constant = run_batch(batch.select([0, 1, 2, 4, 9, 11]), SECONDS)
    assert np.nanmax(np.abs(result.d - constant.d)) > 1e-3  # the timing changed the run


def test_faults_latched_mid_run_match():
    """A low velocity limit latches VELOCITY after some ticks: zero torque from then on, in both loops."""
    limits = SafetyLimits(velocity_limit=(0.6, 0.9))
    q0 = np.radians([[180.0, 4.0], [170.0, 25.0], [185.0, 45.0]])
    batch = LegBatch((PatientModel(), PatientModel(effort=1.0), PatientModel()), q0=q0, safety=limits)
    result = run_batch(batch, 0.1)
    for i in range(len(batch)):
        history = single_leg_history(batch, i, 0.1)
        assert_leg_equal(result, i, history)
        first = int(np.flatnonzero(column(history, "latched"))[0])
        assert first > 0 and np.all(result.tau[first:, i] == 0.0)
    assert np.all(result.latched & Fault.VELOCITY)


def test_batch_equals_build_loop_session():
    """One leg: the reference built by ``build_loop`` itself (its own path), not by the test's copy of it."""
    q0 = (3.0, 0.5)
    config = LoopConfig(q0=q0, safety=LIMITS)
    loop = build_loop(config, clock=FakeClock())
    loop.run_for(SECONDS)
    result = run_batch(LegBatch((config.patient,), q0=np.array([q0]), safety=LIMITS), SECONDS)
    assert_leg_equal(result, 0, loop.history())


@pytest.mark.parametrize("legs", [[0], [PAST_RANGE, 13, 17]])
def test_a_leg_runs_the_same_alone_or_among_others(batch, batch_result, legs):
    """Bit for bit: nothing in a tick mixes legs or depends on N."""
    alone = run_batch(batch.select(legs), 0.5)
    for j, i in enumerate(legs):
        for name in ("q", "tau", "d", "a_hat"):
            np.testing.assert_array_equal(
                getattr(alone, name)[:, j], getattr(batch_result, name)[:500, i], err_msg=name
            )


def test_decimated_record_and_window_summary(batch, batch_result):
    legs = [0, 4]
    sub = run_batch(batch.select(legs), 0.5, record_every=10, window=0.25)
    np.testing.assert_array_equal(sub.q, batch_result.q[:500:10][:, legs])
    np.testing.assert_array_equal(sub.t, np.arange(0, 500, 10) * 1e-3)
    d = batch_result.d[250:500, legs]
    np.testing.assert_allclose(sub.rms_abs_d, np.sqrt(np.mean(d**2, axis=0)), rtol=1e-12)


@pytest.mark.slow
def test_cycle_metrics_equal_the_cycle_tracker():
    """Per-cycle figures (``metrics.CycleTracker``'s) over two gait cycles of one walking patient."""
    gains = FieldGains().replace(tangential_push=75.0)  # c = 0.75 m/s: two cycles in 4 s
    batch = LegBatch((PatientModel(effort=0.5),), gains=gains, safety=LIMITS)
    seconds = 4.2
    result = run_batch(batch, seconds, record_every=100)
    path = batch.paths.paths[0]
    plant = SimulatedLeg(
        path, batch.patients[0], 1000.0, batch.q0[0], default_cycle_time=path.length / gains.free_speed
    )
    ctrl = AdaptiveFFC(path, gains=gains, true_theta=plant.theta)
    loop = ControlLoop(plant, ctrl, clock=FakeClock(), safety_limits=LIMITS)
    loop.run_for(seconds)
    ref = loop.completed_cycles
    assert len(ref) == 2 and result.cycles.rms_abs_d.shape == (1, 2)
    for name in ("t_start", "duration", "rms_abs_d", "peak_abs_d", "fraction_in_tunnel", "assistance_ratio",
                 "a_hat_error", "robot_positive_work", "patient_positive_work"):  # fmt: skip
        want = np.array([getattr(c, name) for c in ref])
        np.testing.assert_allclose(getattr(result.cycles, name)[0], want, rtol=1e-9, atol=1e-12, err_msg=name)


def test_unsupported_patients_and_bad_input_raise():
    with pytest.raises(InvalidParameter, match="torque_noise"):
        LegBatch((PatientModel(effort=0.5, torque_noise=1.0),))
    with pytest.raises(InvalidParameter, match="encoder_counts"):
        LegBatch((PatientModel(encoder_counts=4096),))
    with pytest.raises(InvalidParameter, match="sensor_noise"):
        LegBatch((PatientModel(sensor_noise=0.001),))
    with pytest.raises(InvalidParameter, match="q0"):
        LegBatch((PatientModel(),), q0=np.zeros((2, 2)))
    with pytest.raises(GainSetNotAllowed):
        LegBatch((PatientModel(),), gains=FieldGains.paper())
    with pytest.raises(InvalidParameter, match="record_every"):
        run_batch(LegBatch((PatientModel(),)), 0.01, record_every=0)
    with pytest.raises(InvalidParameter, match="window"):
        run_batch(LegBatch((PatientModel(),)), 0.01, window=0.0)


def test_legs_do_not_interact_whatever_the_batch_around_them(batch):
    """Each leg of a 100-leg batch (the twenty, each five times, shuffled) gets bit for bit what it gets in
    the twenty-leg batch, over 0.2 s: no leg reads another's state, gains or patient, whatever its index
    (and whether the batch runs serially or in parallel, which the batch's size decides). The speed of the
    batch is measured in ``benchmarks/bench_batch.py``, not here."""
    alone = run_batch(batch, 0.2, record_every=50)
    legs = np.random.default_rng(3).permutation(np.arange(100) % N_LEGS)
    mixed = run_batch(batch.select(legs), 0.2, record_every=50)
    assert mixed.q.shape == (len(alone.t), 100, 2) and len(alone.t) == 4
    for name in ("q", "tau", "d", "a_hat"):
        np.testing.assert_array_equal(getattr(mixed, name), getattr(alone, name)[:, legs], err_msg=name)
    for name in ("faults_seen", "latched", "saturated_ticks", "peak_tau"):
        np.testing.assert_array_equal(getattr(mixed, name), getattr(alone, name)[legs], err_msg=name)
    assert np.any(alone.latched != 0) and np.any(alone.saturated_ticks > 0), "legs that differ in what they hit"


@pytest.mark.slow
def test_progressive_assistance_runs_the_same_in_both_loops():
    """Progressive assistance from the first tick, one passive patient and one walking: the batch steps each leg's
    field level at the cycles the single-leg loop does, to the same levels, and the legs move as there."""
    settings = ProgressionSettings()
    patients = (PatientModel(), PatientModel(effort=0.6))
    batch = LegBatch(patients, progression=settings)
    seconds = 40.0
    result = run_batch(batch, seconds)
    for i, patient in enumerate(patients):
        loop = build_loop(LoopConfig(patient=patient, history_seconds=seconds + 1.0), clock=FakeClock())
        loop.submit(C.StartProgression(settings))
        loop.run_for(seconds)
        ref = loop.status().progression.steps
        assert len(ref) >= 2, "the level stepped down in this run"
        assert result.steps[i] == ref
        assert result.field_level[i] == loop.controller.assistance
        assert_leg_equal(result, i, loop.history())
        cycles = loop.completed_cycles
        np.testing.assert_allclose(result.cycles.field_level[i][: len(cycles)], [c.field_level for c in cycles],
                                   rtol=0, atol=1e-12)  # fmt: skip
    without = run_batch(LegBatch(patients), seconds, record_every=1000)
    assert np.all(without.field_level == 1.0) and without.steps == ((), ())
    assert np.all(without.cycles.field_level[~np.isnan(without.cycles.field_level)] == 1.0)


def test_a_ceiling_below_one_is_ramped_to_at_the_start_as_in_the_single_leg_loop():
    settings = ProgressionSettings(ceiling=0.9)
    seconds = 2.0
    result = run_batch(LegBatch((PatientModel(effort=0.5),), progression=settings), seconds)
    loop = build_loop(LoopConfig(patient=PatientModel(effort=0.5), history_seconds=seconds + 1.0), clock=FakeClock())
    loop.submit(C.StartProgression(settings))
    loop.run_for(seconds)
    assert result.field_level[0] == loop.controller.assistance == 0.9
    assert_leg_equal(result, 0, loop.history())


def test_a_progression_floor_that_would_hold_adaptation_is_refused():
    with pytest.raises(InvalidParameter, match="freeze level"):
        LegBatch((PatientModel(),), progression=ProgressionSettings(floor=0.1))


def test_a_leg_whose_fault_latches_gets_its_progression_paused_at_the_clinician_s_level():
    """The fault injected as the supervisor's latched state: only that leg's progression pauses and returns to the
    clinician's level (1 in a study), at once and once, as ``progression_loop.on_fault`` does in the single-leg
    loop; the other legs keep their level and go on stepping."""
    from types import SimpleNamespace

    from exoffc_core.batch.loop import hold_faulted
    from exoffc_core.control.progression import Progression

    settings = ProgressionSettings()
    schedules = [Progression(settings, 1.0) for _ in range(3)]
    cycle = iter(range(1, 10_000))

    def on_target():
        return SimpleNamespace(cycle=next(cycle), rms_abs_d=0.001, peak_abs_d=0.002)

    for _ in range(12):  # two steps down each
        for p in schedules:
            p.after_cycle(on_target())
    assert [p.level for p in schedules] == pytest.approx([0.9, 0.9, 0.9])
    level, target, rate = np.full(3, 0.9), np.full(3, 0.9), np.full(3, 0.05)
    held = np.zeros(3, dtype=bool)
    hold_faulted(schedules, np.array([0, 4, 0]), held, level, target, rate)
    assert held.tolist() == [False, True, False]
    assert level.tolist() == [0.9, 1.0, 0.9] and target.tolist() == [0.9, 1.0, 0.9] and rate[1] == 0.0
    assert schedules[1].paused and schedules[1].level == 1.0
    assert schedules[1].after_cycle(on_target()) is None, "paused: no more steps for the faulted leg"
    steps = len(schedules[1].steps)
    schedules[1].level = 0.5  # a second call must not reset a leg already held
    hold_faulted(schedules, np.array([0, 4, 0]), held, level, target, rate)
    assert schedules[1].level == 0.5 and len(schedules[1].steps) == steps
    for _ in range(7):
        schedules[0].after_cycle(on_target())
    assert schedules[0].level == pytest.approx(0.85) and not schedules[0].paused
