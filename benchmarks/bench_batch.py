"""Batched closed loop: leg-steps per second against N, beside the single-leg loop.

Run: ``python benchmarks/bench_batch.py [--seconds 0.2] [--sizes 1 100 1000 10000]
[--threads K] [--repeat 3] [--cold-compile]`` (about 30 s with the defaults; building the three reference
paths takes a few seconds of it). A leg-step is one 1 kHz control tick of one leg, plant included.
Legs are de Leva bodies of three statures, half of them walking (effort 0.5). Wall time and
process CPU time are both given, the best of ``--repeat`` runs, since the machine may be shared.

The kernel path in use is printed first (``batch_kernels.describe``), then the first-call cost of
each compiled kernel in this process (a JIT compile, or a load from numba's on-disk cache when
an earlier run left one); ``--cold-compile`` also times the compile from an empty cache in a
fresh process (numba's cache pointed at a temporary directory).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc

import numpy as np

from exoffc_core.batch import kernels as batch_kernels
from exoffc_core.batch.loop import LegBatch, run_batch
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.model.path_kernels import NEWTON_ITERATIONS
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.sim.patient import PatientModel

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


def cold_compile_seconds() -> str:
    """First run_batch of one and of 1000 legs in a fresh process with an empty numba cache: the JIT cost."""
    code = (
        "import time; t0 = time.perf_counter()\n"
        "import numpy as np\n"
        "from exoffc_core.batch import kernels as batch_kernels\n"
        "from exoffc_core.batch.loop import LegBatch, run_batch\n"
        "from exoffc_core.sim.patient import PatientModel\n"
        "b = LegBatch(tuple(PatientModel(effort=0.5) for _ in range(1000)))\n"
        "t1 = time.perf_counter(); run_batch(b.select([0]), 0.002); run_batch(b, 0.002); t2 = time.perf_counter()\n"
        "parts = ', '.join(f'{k} {v:.2f}' for k, v in sorted(batch_kernels.compile_seconds.items()))\n"
        "print(f'{t2 - t1:.1f} s for the first ticks (serial and parallel kernels; {parts} s)')\n"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return out.stdout.strip()


def main(seconds: float = 0.2, sizes: tuple[int, ...] = (1, 100, 1000, 10000), repeat: int = 3,
         cold: bool = False) -> None:  # fmt: skip
    base = LegBatch(population(max(sizes)))
    ticks = round(seconds * base.rate_hz)
    t0 = time.perf_counter()
    run_batch(base.select([0]), 2 * base.period)  # first call: compile (or load) the serial kernels ...
    run_batch(base.select(np.arange(min(max(sizes), 100))), 2 * base.period)  # ... and the parallel ones
    first_call = time.perf_counter() - t0
    print(f"kernel path: {batch_kernels.describe()}")
    print(f"integrator RK4, {base.substeps} substeps per {base.period * 1e3:g} ms tick; projection: Newton ≤ "
          f"{NEWTON_ITERATIONS} iterations from the last phase; {ticks} ticks per size, best of {repeat}")  # fmt: skip
    used = [k for k in batch_kernels._kernels.values() if k.signatures]
    hits = sum(any(k.stats.cache_hits.values()) for k in used)
    parts = ", ".join(f"{k} {v:.2f}" for k, v in sorted(batch_kernels.compile_seconds.items()))
    print(f"first call of the kernels in this process: {first_call:.2f} s ({parts} s; {hits} of the "
          f"{len(used)} kernels used loaded from numba's cache, the rest compiled)")  # fmt: skip
    if cold:
        print(f"cold compile (empty cache, fresh process): {cold_compile_seconds()}")
    print("       N   leg-steps/s (wall)   leg-steps/s (CPU)   ms per tick   × real time   peak memory per leg")
    for n in sizes:
        batch = base.select(np.arange(n))
        run_batch(batch, 2 * batch.period)  # warm-up
        runs = [timed(lambda b=batch: run_batch(b, seconds, record_every=ticks)) for _ in range(repeat)]
        wall, cpu = min(r[0] for r in runs), min(r[1] for r in runs)
        tracemalloc.start()  # apart from the timing: tracing slows every allocation
        run_batch(batch, 10 * batch.period, record_every=10)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(f"  {n:6d}   {n * ticks / wall:18,.0f}   {n * ticks / cpu:17,.0f}   {wall / ticks * 1e3:11.3f}"
              f"   {ticks * base.period / wall:11.1f}   {peak / n / 1e3:14.1f} kB")  # fmt: skip
    loop = build_loop(LoopConfig(patient=population(2)[1]), clock=FakeClock())
    wall, cpu = timed(lambda: loop.run_for(seconds))
    print(f"single-leg ControlLoop (telemetry, metrics included): {ticks / wall:,.0f} steps/s wall, "
          f"{ticks / cpu:,.0f} per CPU-s ({ticks / wall * base.period:.1f}× real time)")  # fmt: skip


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.2, help="loop time per size [s]")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 100, 1000, 10000], help="batch sizes N")
    parser.add_argument("--threads", type=int, default=None, help="numba threads (default: one per core)")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per size (the best is shown)")
    parser.add_argument("--cold-compile", action="store_true", help="also time the JIT compile from an empty cache")
    args = parser.parse_args()
    if args.threads:
        batch_kernels.set_threads(args.threads)
    main(args.seconds, tuple(args.sizes), args.repeat, args.cold_compile)
