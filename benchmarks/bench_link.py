"""Link benchmark: time from losing the device (SIGKILL of the emulator process) to zero torque sent.

Run: ``python benchmarks/bench_link.py [--trials 100]``.

Each trial starts a free-running emulator in a process of its own (forked, so a trial costs
little), builds the control loop on it over UDP on 127.0.0.1, arms it and lets it drive the
emulated leg for ``--run`` seconds at 1 kHz on its background thread. Then it kills the emulator
with SIGKILL and records, on the host's monotonic clock, every torque the loop sends. Printed:

- kill → zero torque: from the instant before ``os.kill`` to the first command after which every
  command sent is zero (the goal is ≤ 20 ms; the host watchdog is max(3 T, 10 ms));
- kill → fault latched: to the supervisor's WATCHDOG event (its time is the tick's);
- the link's round trip and the rate over the last second before the kill.

Figures are reported, never asserted.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import signal
import time

import numpy as np

from exoffc_core.hardware.emulator.cli import run_emulator
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.process import LoopConfig, build_loop


def _serve(ready) -> None:
    run_emulator(0, "127.0.0.1", ready=ready)


def trial(run_s: float) -> dict:
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_serve, args=(child,), daemon=True)
    proc.start()
    port = parent.recv()
    loop = build_loop(LoopConfig(hardware=f"127.0.0.1:{port}", history_seconds=2.0))
    sent: list[tuple[float, bool]] = []
    apply = loop.plant.apply

    def recording_apply(tau) -> None:
        sent.append((time.monotonic(), bool(np.all(np.asarray(tau) == 0.0))))
        apply(tau)

    loop.plant.apply = recording_apply  # type: ignore[method-assign]
    try:
        loop.start()
        time.sleep(0.1)  # the first disarmed frames clear the device's latch from the connect
        armed = loop.submit(C.Arm()).result(2.0)
        time.sleep(run_s)
        quality = loop.plant.quality()
        if not (armed.accepted and loop.armed):
            return {"error": armed.reason or loop.fault}
        t_kill = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        time.sleep(0.15)
        events = [e for e in loop.status().fault_log if e["cause"] == "WATCHDOG"]
    finally:
        loop.close()
        if proc.is_alive():  # a trial that never armed: its emulator must not outlive it
            proc.kill()
        proc.join(2.0)
    after = [(t, zero) for t, zero in sent if t > t_kill]
    last_nonzero = max((i for i, (_, zero) in enumerate(after) if not zero), default=-1)
    first_zero_for_good = after[last_nonzero + 1][0] if last_nonzero + 1 < len(after) else float("nan")
    return {
        "zero_ms": (first_zero_for_good - t_kill) * 1e3,
        "latched_ms": (events[0]["time"] - t_kill) * 1e3 if events else float("nan"),
        "latency_ms": quality.latency_ms,
        "rate_hz": quality.rate_hz,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--run", type=float, default=0.8, help="seconds armed before the kill (≥ the 0.5 s ramp)")
    a = p.parse_args()
    results, errors = [], []
    t0 = time.monotonic()
    for i in range(a.trials):
        r = trial(a.run)
        (errors if "error" in r else results).append(r)
        if (i + 1) % 10 == 0:
            print(f"  {i + 1}/{a.trials} trials ({time.monotonic() - t0:.0f} s)", flush=True)
    print(f"trials: {len(results)} measured, {len(errors)} not armed {[e['error'] for e in errors][:3]}")
    for key, label in (("zero_ms", "kill -> zero torque [ms]"), ("latched_ms", "kill -> WATCHDOG latched [ms]"),
                       ("latency_ms", "round trip before the kill [ms]"),
                       ("rate_hz", "state rate before [Hz]")):  # fmt: skip
        x = np.array([r[key] for r in results], dtype=float)
        x = x[np.isfinite(x)]
        if x.size:
            print(f"{label:34s} n={x.size:3d}  median {np.median(x):7.2f}  p90 {np.percentile(x, 90):7.2f}  "
                  f"max {x.max():7.2f}  min {x.min():7.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
