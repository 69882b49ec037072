"""Our plant beside MuJoCo's ``mj_step`` (the engine a researcher would otherwise pick): speed and agreement.

Run: ``python benchmarks/bench_mujoco.py [--seconds 6] [--repeats 3]`` (about 25 s; needs the
optional ``mujoco`` package). Both plants are the Table 1 leg (MuJoCo's as MJCF from
``mujoco_leg.mjcf_leg``), classical RK4 with 4 substeps per 1 ms tick. It prints:

1. plant only: ``SimulatedLeg.apply`` and ``MujocoLeg.apply`` (one 1 kHz tick = 4 RK4 substeps),
   with and without ``read``, and MuJoCo's engine alone (one ``mj_step(..., nstep)`` call: no
   Python per tick);
2. how far the two plants' trajectories are apart in an open-loop passive swing (2 s);
3. the single-leg ``ControlLoop`` (telemetry and metrics included, ``FakeClock``: as fast as it
   goes) with each plant, same config and gains, ``--seconds`` of loop time: steps/s and × real time;
4. how far the two closed-loop runs are apart after ``--seconds``.

Wall and process CPU time are both given (the machine may be shared); each figure is the best
of ``--repeats`` interleaved runs.
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import mujoco
import numpy as np
from mujoco_leg import MujocoLeg, mujoco_loop

from exoffc_core.model.gait_path import GaitPath
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.sim.simulated_leg import SimulatedLeg

Q0_SWING = np.radians([150.0, 40.0])
"""Start of the open-loop swing [rad]: thigh 30° forward of hanging, knee flexed 40°."""


def timed(fn: Callable[[], object]) -> tuple[float, float]:
    """(wall, CPU) seconds of one call."""
    c0, w0 = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def best(runs: list[tuple[float, float]]) -> tuple[float, float]:
    """The fastest wall and the fastest CPU time of several runs."""
    return min(r[0] for r in runs), min(r[1] for r in runs)


def plant_only(path: GaitPath, ticks: int, repeats: int) -> None:
    """Ticks per second of each plant's ``apply`` (and ``read`` + ``apply``) under a varied torque."""
    taus = [np.array([5.0 * np.sin(0.01 * k), -2.0 + np.cos(0.013 * k)]) for k in range(ticks)]
    plants = {"SimulatedLeg": SimulatedLeg(path, q0=Q0_SWING), "MujocoLeg": MujocoLeg(q0=Q0_SWING)}
    results: dict[str, dict[str, list[tuple[float, float]]]] = {n: {"apply": [], "read+apply": []} for n in plants}

    def apply_only(plant) -> None:
        for tau in taus:
            plant.apply(tau)

    def read_apply(plant) -> None:
        for tau in taus:
            plant.read()
            plant.apply(tau)

    for _ in range(repeats):
        for name, plant in plants.items():
            plant.reset(Q0_SWING)
            results[name]["apply"].append(timed(lambda p=plant: apply_only(p)))
            plant.reset(Q0_SWING)
            results[name]["read+apply"].append(timed(lambda p=plant: read_apply(p)))
    leg = plants["MujocoLeg"]
    engine = []
    for _ in range(repeats):
        leg.reset(Q0_SWING)
        engine.append(timed(lambda: mujoco.mj_step(leg.model, leg.data, ticks * leg.substeps)))
    print(f"\n1. plant only, {ticks} ticks of 1 ms (4 RK4 substeps each), best of {repeats}")
    print("   plant                     call           µs/tick (wall)   ticks/s (wall)   ticks/s (CPU)")
    rows = [(n, k, best(v)) for n, r in results.items() for k, v in r.items()]
    rows.append(("MuJoCo engine alone", "mj_step×nstep", best(engine)))
    for name, call, (wall, cpu) in rows:
        print(f"   {name:24s}  {call:13s}  {wall / ticks * 1e6:15.2f}   {ticks / wall:14,.0f}   {ticks / cpu:13,.0f}")


def closed_loop(seconds: float, repeats: int) -> None:
    """The single-leg ControlLoop with each plant: speed, convergence and how far the runs are apart."""
    config = LoopConfig()
    builders = {"SimulatedLeg": build_loop, "MujocoLeg": mujoco_loop}
    ticks = round(seconds * config.rate_hz)
    runs: dict[str, list[tuple[float, float]]] = {n: [] for n in builders}
    first = {}
    for r in range(repeats):
        for name, build in builders.items():
            loop = build(config, clock=FakeClock())
            runs[name].append(timed(lambda lp=loop: lp.run_for(seconds)))
            if r == 0:
                first[name] = loop
            else:
                loop.close()
    g = config.gains
    print(f"\n3. single-leg ControlLoop, {seconds:g} s of loop time ({ticks} ticks), default config: gains "
          f"'{g.name}' (K_ft {g.tangential_push:g} N, K_dt {g.tangential_damping:g} N·s/m, c = {g.free_speed:g} m/s), "
          f"mode {config.mode}, start (170°, 25°); best of {repeats}")  # fmt: skip
    print("   plant          steps/s (wall)   × real time (wall)   steps/s (CPU)   × real time (CPU)"
          "   RMS |d| per cycle [mm]")  # fmt: skip
    for name in builders:
        wall, cpu = best(runs[name])
        rms = ", ".join(f"{c.rms_abs_d * 1e3:.4f}" for c in first[name].completed_cycles)
        print(f"   {name:13s}  {ticks / wall:14,.0f}   {seconds / wall:18.2f}   {ticks / cpu:13,.0f}"
              f"   {seconds / cpu:17.2f}   {rms}")  # fmt: skip
    a, b = first["SimulatedLeg"], first["MujocoLeg"]
    ha, hb = a.history(), b.history()
    dq, dqd = np.abs(column(ha, "q") - column(hb, "q")), np.abs(column(ha, "qd") - column(hb, "qd"))
    dd = np.nanmax(np.abs(column(ha, "d") - column(hb, "d")))
    dfoot = np.abs(column(ha, "foot") - column(hb, "foot")).max()
    dtau = np.abs(column(ha, "tau") - column(hb, "tau")).max()
    drms = max(abs(x.rms_abs_d - y.rms_abs_d) for x, y in zip(a.completed_cycles, b.completed_cycles))
    print(f"\n4. closed loop, SimulatedLeg − MujocoLeg over {seconds:g} s: max |Δq| {dq.max():.2e} rad "
          f"(at {seconds:g} s: {dq[-1].max():.2e}), max |Δq̇| (estimated) {dqd.max():.2e} rad/s, max |Δd| {dd:.2e} m, "
          f"max |Δfoot| {dfoot:.2e} m, max |Δτ| {dtau:.2e} N·m, max |ΔRMS |d|| per cycle {drms:.2e} m")  # fmt: skip
    for loop in (a, b):
        loop.close()


def open_loop(path: GaitPath, seconds: float) -> None:
    """Max state difference of a passive swing from (150°, 40°) at rest, each plant on its own."""
    ours, theirs = SimulatedLeg(path, q0=Q0_SWING), MujocoLeg(q0=Q0_SWING)
    worst = np.zeros(4)
    for _ in range(round(seconds / ours.period)):
        ours.apply(np.zeros(2))
        theirs.apply(np.zeros(2))
        sa, sb = ours.read(), theirs.read()
        worst = np.maximum(worst, np.abs(np.concatenate([sa.q_true - sb.q_true, sa.qd_true - sb.qd_true])))
    print(f"\n2. open loop, passive swing from (150°, 40°) at rest, {seconds:g} s: max |Δq| {worst[:2].max():.2e} rad, "
          f"max |Δq̇| {worst[2:].max():.2e} rad/s (at {seconds:g} s: |Δq| "
          f"{np.abs(ours.read().q_true - theirs.read().q_true).max():.2e} rad)")  # fmt: skip


def main(seconds: float = 6.0, repeats: int = 3, plant_ticks: int = 5000) -> None:
    w0, c0 = time.perf_counter(), time.process_time()
    path = GaitPath.normative()
    ours, theirs = SimulatedLeg(path), MujocoLeg()
    print(
        f"Python {platform.python_version()}, numpy {np.__version__}, MuJoCo {mujoco.__version__}, {platform.machine()}"
    )
    print(f"ours:   SimulatedLeg, closed-form q̈ + classical RK4, compiled (sim.plant_kernels), "
          f"{ours.substeps} × {ours.period / ours.substeps * 1e3:g} ms per {ours.period * 1e3:g} ms tick")  # fmt: skip
    print(f"MuJoCo: MujocoLeg, {theirs.integrator} (MJCF of the Table 1 leg, no contacts, no damping/armature)")
    plant_only(path, plant_ticks, repeats)
    open_loop(path, 2.0)
    closed_loop(seconds, repeats)
    print(f"\ntotal: {time.perf_counter() - w0:.1f} s wall, {time.process_time() - c0:.1f} s CPU")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="loop time of each closed-loop run [s]")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved runs per figure (the best is shown)")
    parser.add_argument("--plant-ticks", type=int, default=5000, help="ticks per plant-only run")
    args = parser.parse_args()
    main(args.seconds, args.repeats, args.plant_ticks)
