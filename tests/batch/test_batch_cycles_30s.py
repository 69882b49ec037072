"""The batched loop against the single-leg loop over 30 s: per-gait-cycle metrics.

The batched loop's acceptance criterion: "batched against single-leg ≤ 1e-9 per sample over the
first second, and per-cycle metrics within 1 % over 30 s, on 20 random legs including some that hit
limits". The first second is ``test_batch_loop``; this is the 30 s part. Twenty random legs
(seeded): de Leva bodies of random mass, stature, sex and exoskeleton links, three of them heavy (a
big body plus heavy links: the knee's 30 N·m saturates on thousands of ticks); patients passive or
walking with random effort, knee/hip flexion weakness, spasticity, tremor, their own gait clock,
passive damping; random start poses, two with the knee inside the ROM band. All in one ``LegBatch``
under low limits, so that TORQUE_LIMIT and RATE_LIMIT engage on most legs, ROM_NEAR on many, and
some knees go past full extension mid-run (ROM_PAST latches after one to four completed cycles, at
5–13 s). Each leg is also run alone in what ``build_loop(LoopConfig(...))`` builds (its own path,
``ControlLoop`` + ``SimulatedLeg`` + ``AdaptiveFFC``), on a fake clock, in a pool of two worker
processes while the batch runs in this one.

Compared per leg: the number of completed cycles, every figure of every cycle (``metrics.CycleTracker``
in the single-leg loop, ``batch_metrics.CycleAccumulator`` in the batch) within 1 % (with an absolute
floor per figure, see ``FLOORS``), the OR of the fault bits over the run, the latched bits at the end
and the number of ticks a limit changed the torque. ``pytest -s`` prints the largest differences seen.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing as mp
import time

import numpy as np
import pytest

from exoffc_core.batch.loop import LegBatch, run_batch
from exoffc_core.control.gains import FieldGains
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import FLAG_SATURATED, column
from exoffc_core.safety.supervise import Fault, SafetyLimits
from exoffc_core.sim.patient import PatientModel

pytestmark = pytest.mark.slow

N_LEGS = 20
SECONDS = 30.0
SEED = 30
STRIDE = 10
"""Keep every this-many ticks of q from both loops (reported, not asserted: how far apart they drift)."""
GAINS = FieldGains()
RATE_HZ = 1000.0
LIMITS = SafetyLimits(torque_limit=(60.0, 30.0), torque_rate_limit=(5000.0, 2000.0))
HEAVY = (5, 12, 17)
"""Legs with a 115–140 kg body and 6–10 kg + 4–6 kg exoskeleton links."""
NEAR_BAND = (3, 14)
"""Legs started with the knee at 3° and 1.5°, inside the 5° ROM band above full extension."""
RTOL = 0.01
"""The acceptance criterion's 1 % per cycle."""
FLOORS = {
    # Absolute floors: |batch − single| ≤ max(RTOL · |single|, floor). They matter only where a
    # figure is (near) zero and a relative error means nothing; elsewhere 1 % is the bound.
    "t_start": 1e-3,  # [s] one control period: a cycle boundary is a tick, so no finer time exists
    "duration": 1e-3,  # [s] likewise (durations are ~2.4–3.3 s here, so 1 % ≫ a tick anyway)
    "rms_abs_d": 1e-5,  # [m] 10 µm = 0.02 % of the tunnel half-width D_t = 5 cm (cycles here: ≥ 1 mm)
    "peak_abs_d": 1e-5,  # [m] as rms_abs_d
    "fraction_in_tunnel": 1e-3,  # in [0, 1]: ~2 ticks of a ~2500-tick cycle (values here ≥ 0.97)
    "robot_positive_work": 1e-3,  # [J] per joint: robot work per cycle is ≥ ~3 J here, 1 mJ is 0.03 % of it
    "patient_positive_work": 1e-3,  # [J] passive patients do (near) zero positive work: 0 vs 1e-12 J is no error
    "assistance_ratio": 1e-3,  # in [0, 1]
    "a_hat_error": 1e-6,  # ‖â − a‖ (units of a): ≥ ~4 here, never near zero; a floor for form only
}
METRICS = tuple(FLOORS)
JOINT_SHAPE = {"robot_positive_work": (2,), "patient_positive_work": (2,)}


def random_legs(seed: int = SEED) -> tuple[tuple[PatientModel, ...], np.ndarray]:
    """Twenty noise-free patients (leg 0 the Table 1 leg) and their start poses [rad], shape (20, 2)."""
    rng = np.random.default_rng(seed)
    patients = [PatientModel()]
    for i in range(1, N_LEGS):
        heavy = i in HEAVY
        body = Anthropometry(
            body_mass=float(rng.uniform(115.0, 140.0) if heavy else rng.uniform(45.0, 110.0)),
            height=float(rng.uniform(1.55, 1.95)),
            sex=str(rng.choice(["female", "male"])),
            exo_thigh_mass=float(rng.uniform(6.0, 10.0) if heavy else rng.uniform(0.0, 3.0)),
            exo_shank_mass=float(rng.uniform(4.0, 6.0) if heavy else rng.uniform(0.0, 2.0)),
        )
        walking = (
            {}
            if i % 2 and not heavy
            else {  # every other patient (and every heavy one) walks along, most of them impaired
                "effort": float(rng.uniform(0.2, 1.0)),
                "knee_flexion_strength": float(rng.choice([1.0, 0.4, 0.1])),
                "hip_flexion_strength": float(rng.choice([1.0, 1.0, 0.6])),
                "spasticity": (float(rng.choice([0.0, 2.0])), float(rng.choice([0.0, 3.0]))),
                "tremor_amplitude": float(rng.choice([0.0, 1.0, 2.0])),
                "cycle_time": None if rng.random() < 0.5 else float(rng.uniform(2.0, 3.5)),
            }
        )
        patients.append(
            PatientModel(anthropometry=body, passive_damping=float(rng.choice([0.0, 0.5, 1.0])),
                         pd_stiffness=float(rng.uniform(2.0, 10.0)), **walking)
        )  # fmt: skip
    q0 = np.radians(np.column_stack([rng.uniform(160.0, 190.0, N_LEGS), rng.uniform(15.0, 45.0, N_LEGS)]))
    q0[NEAR_BAND[0]] = np.radians([178.0, 3.0])
    q0[NEAR_BAND[1]] = np.radians([172.0, 1.5])
    return tuple(patients), q0


def figures(cycles: list, name: str) -> np.ndarray:
    """One figure of ``CycleMetrics`` cycles, shaped as the batch's row of a leg: (C,), per joint (C, 2)."""
    return np.array([getattr(c, name) for c in cycles], dtype=float).reshape(len(cycles), *JOINT_SHAPE.get(name, ()))


def single_leg_run(config: LoopConfig, seconds: float) -> dict:
    """One leg alone, as ``build_loop`` builds a simulated session (run in a worker process: picklable in and out)."""
    loop = build_loop(config, clock=FakeClock())
    try:
        loop.run_for(seconds)
        history = loop.history()
        cycles = loop.completed_cycles
    finally:
        loop.close()
    assert len(history) == round(seconds * config.rate_hz)  # the ring held the whole run
    faults = column(history, "faults").astype(np.int64)
    return {
        "cycles": {n: figures(cycles, n) for n in METRICS},
        "faults_seen": int(np.bitwise_or.reduce(faults)),
        "latched": int(column(history, "latched")[-1]),
        "saturated_ticks": int(np.count_nonzero(column(history, "flags").astype(np.int64) & FLAG_SATURATED)),
        "peak_tau": np.max(np.abs(column(history, "tau")), axis=0),
        "q": column(history, "q")[::STRIDE].copy(),
    }


@pytest.fixture(scope="module")
def runs():
    """(batch result, the 20 single-leg results, wall time [s]): the pool's 20 runs overlap the batch's."""
    patients, q0 = random_legs()
    wall0 = time.perf_counter()
    # spawn: no fork of a process that may hold threads (numba's, the loop's); the worker is this module's.
    with concurrent.futures.ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("spawn")) as pool:
        configs = [
            LoopConfig(gains=GAINS, patient=p, q0=(float(q[0]), float(q[1])), safety=LIMITS, rate_hz=RATE_HZ,
                       history_seconds=SECONDS + 1.0)
            for p, q in zip(patients, q0)
        ]  # fmt: skip
        futures = [pool.submit(single_leg_run, c, SECONDS) for c in configs]
        batch = LegBatch(patients, q0=q0, gains=GAINS, safety=LIMITS, rate_hz=RATE_HZ)  # builds the paths: after submit
        result = run_batch(batch, SECONDS, record_every=STRIDE)
        singles = [f.result() for f in futures]
    return result, singles, time.perf_counter() - wall0


def relative_gap(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(want != 0.0, np.abs(got - want) / np.abs(want), np.where(got == want, 0.0, np.inf))


def test_per_cycle_metrics_within_one_percent_over_30_s(runs):
    result, singles, wall = runs
    worst_rel = dict.fromkeys(METRICS, 0.0)
    worst_abs = dict.fromkeys(METRICS, 0.0)
    for i, single in enumerate(singles):
        ref = single["cycles"]
        n_ref = len(ref["duration"])
        n_got = int(np.count_nonzero(~np.isnan(result.cycles.duration[i])))
        assert n_got == n_ref, f"leg {i}: {n_got} completed cycles in the batch, {n_ref} alone"
        for name in METRICS:
            got = getattr(result.cycles, name)[i, :n_ref]
            want = ref[name]
            assert got.shape == want.shape, (i, name)
            np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=f"leg {i} {name}: NaN pattern")
            fin = np.isfinite(want)
            gap = np.abs(got[fin] - want[fin])
            bound = np.maximum(RTOL * np.abs(want[fin]), FLOORS[name])
            bad = gap > bound
            assert not bad.any(), (
                f"leg {i} {name}: batch {got[fin][bad]} vs single {want[fin][bad]} (bound {bound[bad]})"
            )
            if gap.size:
                worst_abs[name] = max(worst_abs[name], float(gap.max()))
                # Relative to the single-leg value, over values above the floor (where 1 % is the bound).
                big = np.abs(want[fin]) > FLOORS[name]
                if big.any():
                    worst_rel[name] = max(worst_rel[name], float(relative_gap(got[fin], want[fin])[big].max()))
    q_gaps = [float(np.max(np.abs(result.q[:, i] - s["q"]))) for i, s in enumerate(singles)]
    n_cycles = sum(len(s["cycles"]["duration"]) for s in singles)
    print(f"\n{N_LEGS} legs × {SECONDS:g} s, {n_cycles} completed cycles; batch ∥ single-leg pool: {wall:.1f} s wall")
    worst = int(np.argmax(q_gaps))
    print(f"max |Δq| over {SECONDS:g} s (every {STRIDE}th tick): {q_gaps[worst]:.3g} rad (leg {worst}), median "
          f"{np.median(q_gaps):.3g} rad")  # fmt: skip
    for name in METRICS:
        print(f"  {name:24s} max rel {worst_rel[name]:.3g}   max abs {worst_abs[name]:.3g}")


def test_same_faults_and_limits_as_the_single_leg_loop(runs):
    result, singles, _ = runs
    for i, single in enumerate(singles):
        assert int(result.faults_seen[i]) == single["faults_seen"], (i, result.faults_seen[i], single["faults_seen"])
        assert int(result.latched[i]) == single["latched"], (i, result.latched[i], single["latched"])
        assert int(result.saturated_ticks[i]) == single["saturated_ticks"], i
        np.testing.assert_allclose(result.peak_tau[i], single["peak_tau"], rtol=0, atol=1e-6, err_msg=f"leg {i}")


def test_the_thirty_seconds_exercise_the_limits_and_many_cycles(runs):
    """What the legs did (the batch's account, equal to the single-leg one by the test above)."""
    result, _, _ = runs
    seen, latched = result.faults_seen, result.latched
    cycles = np.count_nonzero(~np.isnan(result.cycles.duration), axis=1)
    assert np.all(result.limit_hit)
    assert np.count_nonzero(seen & Fault.TORQUE_LIMIT) >= 15
    assert np.count_nonzero(seen & Fault.RATE_LIMIT) == N_LEGS
    assert np.count_nonzero(seen & Fault.ROM_NEAR) >= 5
    assert all(seen[i] & Fault.ROM_NEAR for i in NEAR_BAND)
    # Legs that went past their range mid-run, after completing cycles: ROM_PAST latched, zero torque
    # from then on, and no further cycle (the controller no longer serves the leg).
    fell = np.flatnonzero(latched & Fault.ROM_PAST)
    assert len(fell) >= 2 and np.all(cycles[fell] >= 1), (fell, cycles[fell])
    assert np.all(result.tau[-1, fell] == 0.0)
    assert np.count_nonzero(latched) == len(fell)
    # The others walked on: most of the 30 s in cycles.
    assert np.all(np.delete(cycles, fell) >= 8), cycles
    assert cycles.sum() >= 150
