"""Batched closed loop (issue 7, item 1): leg-steps per second against N, beside the single-leg loop.

Run: ``python benchmarks/bench_batch.py [--seconds 0.2] [--sizes 1 100 1000 10000]`` (about 30 s
with the defaults; building the three reference paths takes a few seconds of it). A leg-step is
one 1 kHz control tick of one leg, plant included. Legs are de Leva bodies of three statures,
half of them walking (effort 0.5); wall time and process CPU time are both given, since the
machine may be shared.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from exoffc_core.anthropometry import Anthropometry
from exoffc_core.batch_loop import LegBatch, run_batch
from exoffc_core.clock import FakeClock
from exoffc_core.gait_path import NEWTON_ITERATIONS
from exoffc_core.loop_process import LoopConfig, build_loop
from exoffc_core.patient import PatientModel

BODIES = ((1.62, "female"), (1.75, "male"), (1.90, "male"))


def population(n: int) -> tuple[PatientModel, ...]:
    out = []
    for i in range(n):
        height, sex = BODIES[i % len(BODIES)]
        body = Anthropometry(body_mass=55.0 + (i * 7) % 50, height=height, sex=sex)
        out.append(PatientModel(anthropometry=body, effort=0.5 if i % 2 else 0.0))
    return tuple(out)


def timed(fn) -> tuple[float, float]:
    c0, w0 = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def main(seconds: float = 0.2, sizes: tuple[int, ...] = (1, 100, 1000, 10000)) -> None:
    base = LegBatch(population(max(sizes)))
    ticks = round(seconds * base.rate_hz)
    print(f"integrator RK4, {base.substeps} substeps per {base.period * 1e3:g} ms tick; projection: Newton ≤ "
          f"{NEWTON_ITERATIONS} iterations from the last phase; {ticks} ticks per size")  # fmt: skip
    print("       N   leg-steps/s (wall)   leg-steps/s (CPU)   ms per tick   peak memory per leg")
    for n in sizes:
        batch = base.select(np.arange(n))
        run_batch(batch, 2 * batch.period)  # warm-up
        wall, cpu = timed(lambda b=batch: run_batch(b, seconds, record_every=ticks))
        tracemalloc.start()  # apart from the timing: tracing slows every allocation
        run_batch(batch, 10 * batch.period, record_every=10)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(f"  {n:6d}   {n * ticks / wall:18,.0f}   {n * ticks / cpu:17,.0f}   {wall / ticks * 1e3:11.3f}"
              f"   {peak / n / 1e3:14.1f} kB")  # fmt: skip
    loop = build_loop(LoopConfig(patient=population(2)[1]), clock=FakeClock())
    wall, cpu = timed(lambda: loop.run_for(seconds))
    print(f"single-leg ControlLoop (telemetry, metrics included): {ticks / wall:,.0f} steps/s wall, "
          f"{ticks / cpu:,.0f} per CPU-s ({ticks / wall * base.period:.1f}× real time)")  # fmt: skip


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.2, help="loop time per size [s]")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 100, 1000, 10000], help="batch sizes N")
    args = parser.parse_args()
    main(args.seconds, tuple(args.sizes))
