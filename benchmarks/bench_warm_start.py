"""Warm start: how much sooner |d| settles for a returning patient when adaptation starts from a stored â.

Run: ``python benchmarks/bench_warm_start.py [--learn-seconds 60] [--run-seconds 40]`` (about
2 min on 2 cores). Every run goes through ``ControlLoop`` with the simulated patient on a fast
clock (``FakeClock``), default gains (``FieldGains()``), adaptive mode.

1. Learn: patient 1 (paper Table 1 leg, seed 1, effort E1 = 0.2) from q0 = (170°, 25°), â(0) = 0,
   for ``--learn-seconds``. Its final â, with l1, l2, the path id/hash, the gains, the learning
   time and the last cycle's RMS |d|, is what a preset's ``LearnedCompensation`` holds.
   The same on another body (de Leva anthropometry, 88 kg, 1.84 m, male; effort 0.6, seed 3):
   its â is what loading the wrong patient's preset would give (the product warns, see
   ``LearnedCompensation.matches``; here it is forced, to measure it).
2. Return: patient 2 (the same Table 1 leg, seed 2, effort E2 = 0.3) from each of three start
   poses, each with three initial estimates: the stored â of patient 1, â = 0, the other
   patient's â; ``--run-seconds`` each.

Per pose, the steady RMS |d| is the smaller of the medians of the per-cycle RMS |d| over the last
5 cycles of the stored-â run and of the â = 0 run (all three runs of a pose are judged against
the same bar). Cycles to settle is the first cycle index k such that cycle k and every later
cycle have RMS |d| ≤ ``--bar`` × steady (1.1); the seconds are that cycle's start time. A run
whose last cycle is above the bar has not settled ("—"). Figures are reported, never asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import multiprocessing as mp
import os
import statistics
import time

import numpy as np

from exoffc_core.control.gains import FieldGains
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.presets.schema import (
    LearnedCompensation,
    path_hash,
)
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import FLAG_SATURATED, column
from exoffc_core.sim.patient import PatientModel

E1, E2 = 0.2, 0.3
NOISE = {"sensor_noise": 2e-4, "torque_noise": 0.5}
LEARN_POSE_DEG = (170.0, 25.0)
POSES_DEG = ((170.0, 25.0), (180.0, 25.0), (180.0, 35.0))
STEADY_CYCLES = 5
PATIENT_1 = PatientModel(effort=E1, seed=1, **NOISE)
OTHER = PatientModel(anthropometry=Anthropometry(body_mass=88.0, height=1.84, sex="male"), effort=0.6, seed=3, **NOISE)
PATIENT_2 = PatientModel(effort=E2, seed=2, **NOISE)
ESTIMATES = ("stored", "zero", "other")
LABELS = {"stored": "stored â (patient 1)", "zero": "â = 0", "other": "other patient's â"}


@dataclasses.dataclass(frozen=True)
class Run:
    """What one run gives back (picklable)."""

    rms: tuple[float, ...]
    """Per-cycle RMS |d| [m]."""
    t_start: tuple[float, ...]
    """Per-cycle start time [s]."""
    a_err_rel: tuple[float, ...]
    """Per-cycle ‖â − a‖ / ‖a‖ at the cycle's end."""
    a_hat: tuple[float, ...]
    a_true: tuple[float, ...]
    l1: float
    l2: float
    path_hash: str
    saturated_ticks: int
    max_abs_tau: float
    wall_s: float


def simulate(job: tuple[PatientModel, tuple[float, float], tuple[float, ...] | None, float]) -> Run:
    """One session: ``patient`` from pose ``q0_deg`` with â(0) = ``a_hat0`` for ``seconds``."""
    patient, q0_deg, a_hat0, seconds = job
    config = LoopConfig(
        gains=FieldGains(), patient=patient, q0=(math.radians(q0_deg[0]), math.radians(q0_deg[1])),
        mode="adaptive", a_hat0=a_hat0, history_seconds=seconds + 1.0,
    )  # fmt: skip
    loop = build_loop(config, clock=FakeClock())
    wall = time.perf_counter()
    loop.run_for(seconds)
    wall = time.perf_counter() - wall
    cycles = loop.completed_cycles
    hist = loop.history()
    flags = column(hist, "flags").astype(np.int64)
    path = loop.controller.path
    return Run(
        rms=tuple(c.rms_abs_d for c in cycles), t_start=tuple(c.t_start for c in cycles),
        a_err_rel=tuple(c.a_hat_error_relative for c in cycles),
        a_hat=tuple(float(x) for x in loop.controller.a_hat), a_true=tuple(float(x) for x in loop.plant.theta),
        l1=path.l1, l2=path.l2, path_hash=path_hash(path),
        saturated_ticks=int(np.count_nonzero(flags & FLAG_SATURATED)),
        max_abs_tau=float(np.max(np.abs(column(hist, "tau")))), wall_s=wall,
    )  # fmt: skip


def learned_of(run: Run, seconds: float) -> LearnedCompensation:
    """What saving a preset after this learning run stores."""
    import datetime as dt

    return LearnedCompensation(
        a_hat=run.a_hat, thigh_length=run.l1, shank_length=run.l2, path_id=PathChoice().path_id,
        path_hash=run.path_hash, gains=FieldGains(), learned_at=dt.datetime.now(dt.UTC).replace(microsecond=0),
        learning_time_s=seconds, final_rms_d_m=run.rms[-1],
    )  # fmt: skip


def settle(rms: tuple[float, ...], bar: float) -> int | None:
    """First k with rms[k:] all ≤ bar (None if the last cycle is above it)."""
    k = len(rms)
    while k > 0 and rms[k - 1] <= bar:
        k -= 1
    return None if k == len(rms) else k


def fmt_vec(v) -> str:
    return "[" + ", ".join(f"{x:7.3f}" for x in v) + "]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--learn-seconds", type=float, default=60.0, help="learning time on patient 1 and the other patient [s]"
    )
    ap.add_argument("--run-seconds", type=float, default=40.0, help="length of each returning-patient run [s]")
    ap.add_argument("--bar", type=float, default=1.1, help="settled: RMS |d| ≤ bar × steady RMS")
    ap.add_argument("--per-cycle", action="store_true", help="also print every run's per-cycle RMS |d|")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    args = ap.parse_args()

    t_all = time.perf_counter()
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers) as pool:
        p1, other = pool.map(simulate, [(PATIENT_1, LEARN_POSE_DEG, None, args.learn_seconds),
                                        (OTHER, LEARN_POSE_DEG, None, args.learn_seconds)])  # fmt: skip
        stored, foreign = learned_of(p1, args.learn_seconds), learned_of(other, args.learn_seconds)
        starts = {"stored": stored.a_hat, "zero": None, "other": foreign.a_hat}
        jobs = [(pose, est) for pose in POSES_DEG for est in ESTIMATES]
        runs = dict(
            zip(jobs, pool.map(simulate, [(PATIENT_2, pose, starts[est], args.run_seconds) for pose, est in jobs]))
        )

    print(f"Warm start: learn {args.learn_seconds:g} s, then {args.run_seconds:g} s per returning run; "
          f"default gains, adaptive, 1 kHz, FakeClock; noise: sensor {NOISE['sensor_noise']:g} rad, "
          f"torque {NOISE['torque_noise']:g} N·m")  # fmt: skip
    print("\nLearning runs (â(0) = 0, q0 = (170°, 25°)):")
    print(
        "  patient             effort  seed  l1 [m]  l2 [m]  cycles  RMS cycle 0 / last [mm]  "
        "‖â−a‖/‖a‖ end  sat. ticks  max|τ| [N·m]"
    )
    for name, model, run in (("patient 1 (Table 1)", PATIENT_1, p1), ("other (88 kg 1.84 m)", OTHER, other)):
        print(f"  {name:20s} {model.effort:5.1f}  {model.seed:4d}  {run.l1:6.3f}  {run.l2:6.3f}  {len(run.rms):6d}  "
              f"{run.rms[0] * 1e3:11.2f} / {run.rms[-1] * 1e3:5.2f}  {run.a_err_rel[-1]:13.3f}  "
              f"{run.saturated_ticks:10d}  {run.max_abs_tau:12.1f}")  # fmt: skip
    print(f"  true a (Table 1 leg):      {fmt_vec(p1.a_true)}")
    print(f"  stored â (patient 1):      {fmt_vec(stored.a_hat)}")
    print(f"  true a (other body):       {fmt_vec(other.a_true)}")
    print(f"  other patient's â:         {fmt_vec(foreign.a_hat)}")
    l1, l2 = p1.l1, p1.l2
    path2 = build_loop(LoopConfig(patient=PATIENT_2), clock=FakeClock()).controller.path
    print(f"  stored preset vs patient 2's context: {stored.matches(l1, l2, path2) or 'matches (may warm-start)'}")
    print(f"  other preset vs patient 2's context:  {foreign.matches(l1, l2, path2) or 'matches'} (forced anyway)")
    for name, lc in (("stored", stored), ("other", foreign)):
        out = lc.within_bounds(FieldGains())
        if out:
            print(f"  {name} â outside the adaptation box: {out}")

    print(f"\nReturning patient 2 (Table 1 leg, seed {PATIENT_2.seed}, effort {E2:g}); "
          f"settled: every later cycle RMS |d| ≤ {args.bar:g} × steady")  # fmt: skip
    print("  start pose     initial estimate       cycles  settle [s]  RMS c0 [mm]  RMS c1 [mm]  steady [mm]  "
          "RMS last [mm]  n cycles  sat. ticks")  # fmt: skip
    settled: dict[str, list[int | None]] = {e: [] for e in ESTIMATES}
    seconds: dict[str, list[float | None]] = {e: [] for e in ESTIMATES}
    for pose in POSES_DEG:
        med = {e: statistics.median(runs[(pose, e)].rms[-STEADY_CYCLES:]) for e in ("stored", "zero")}
        steady = min(med.values())
        for est in ESTIMATES:
            r = runs[(pose, est)]
            k = settle(r.rms, args.bar * steady)
            t = None if k is None else r.t_start[k]
            settled[est].append(k)
            seconds[est].append(t)
            pose_s = f"({pose[0]:.0f}°, {pose[1]:.0f}°)"
            k_s = "—" if k is None else f"{k:d}"
            t_s = "—" if t is None else f"{t:.1f}"
            print(f"  {pose_s:13s}  {LABELS[est]:21s}  {k_s:>6s}  {t_s:>10s}  "
                  f"{r.rms[0] * 1e3:11.2f}  {r.rms[1] * 1e3:11.2f}  "
                  f"{steady * 1e3:11.2f}  {r.rms[-1] * 1e3:13.2f}  "
                  f"{len(r.rms):8d}  {r.saturated_ticks:10d}")  # fmt: skip
        print(f"  {'':13s}  (medians of the last {STEADY_CYCLES} cycles: stored {med['stored'] * 1e3:.2f} mm, "
              f"zero {med['zero'] * 1e3:.2f} mm)")  # fmt: skip

    print("\nSummary (mean over the three poses; a run that never settled is left out and counted):")
    means = {}
    for est in ESTIMATES:
        ks = [k for k in settled[est] if k is not None]
        ts = [t for t in seconds[est] if t is not None]
        missing = len(settled[est]) - len(ks)
        means[est] = (statistics.mean(ks) if ks else math.nan, statistics.mean(ts) if ts else math.nan, missing)
        note = f", {missing} of {len(settled[est])} never settled" if missing else ""
        print(f"  {LABELS[est]:21s}: {means[est][0]:5.2f} cycles to settle, {means[est][1]:5.1f} s{note}")
    ks, kz = means["stored"][0], means["zero"][0]
    ts, tz = means["stored"][1], means["zero"][1]
    if means["stored"][2] or means["zero"][2]:
        print("  stored â vs â = 0: not compared (a run did not settle)")
    else:
        ratio = f"ratio zero/stored {kz / ks:.2f}" if ks > 0 else "stored settled from cycle 0"
        print(f"  stored â vs â = 0: settles {kz - ks:+.2f} cycles ({ratio}), {tz - ts:+.1f} s sooner "
              f"(per pose: stored {settled['stored']} vs zero {settled['zero']} cycles)")  # fmt: skip
    print("  sensitivity to the bar (cycles to settle per pose, — never):")
    for bar in sorted({args.bar, 1.1, 1.25, 1.5}):
        cells = []
        for est in ESTIMATES:
            per_pose = []
            for pose in POSES_DEG:
                steady = min(statistics.median(runs[(pose, e)].rms[-STEADY_CYCLES:]) for e in ("stored", "zero"))
                k = settle(runs[(pose, est)].rms, bar * steady)
                per_pose.append("—" if k is None else str(k))
            cells.append(f"{est} {'/'.join(per_pose):>8s}")
        print(f"    {bar:4.2f} × steady: " + "   ".join(cells))
    if args.per_cycle:
        print("\nPer-cycle RMS |d| [mm]:")
        for name, run in (("learn patient 1", p1), ("learn other", other)):
            print(f"  {name:28s} " + " ".join(f"{x * 1e3:5.2f}" for x in run.rms))
        for (pose, est), run in runs.items():
            print(f"  ({pose[0]:.0f}°, {pose[1]:.0f}°) {est:14s} " + " ".join(f"{x * 1e3:5.2f}" for x in run.rms))
    walls = [r.wall_s for r in runs.values()]
    print(f"\nwall: {time.perf_counter() - t_all:.0f} s total, {args.workers} workers; "
          f"{statistics.mean(walls) / (args.run_seconds * 1000) * 1e3:.3f} ms per tick")  # fmt: skip


if __name__ == "__main__":
    main()
