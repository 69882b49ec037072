"""Link benchmark: losing the device (SIGKILL of the emulator) → zero torque sent, and losing the host
(SIGKILL of the loop's process) → zero torque applied by the device.

Run: ``python benchmarks/bench_link.py [--trials 100] [--host-trials 20] [--load 2]``.

Each trial starts a free-running emulator in a process of its own (forked, so a trial costs
little), builds the control loop on it over UDP on 127.0.0.1, arms it and lets it drive the
emulated leg for ``--run`` seconds at 1 kHz on its background thread (SCHED_FIFO when granted, as
``exoffc serve`` asks). Then it kills the emulator
with SIGKILL and records, on the host's monotonic clock, every torque the loop sends. Printed:

- kill → zero torque: from the instant before ``os.kill`` to the first command after which every
  command sent is zero (the goal is ≤ 20 ms; a state older than the watchdog time, max(3 T, 10 ms),
  gets zero torque);
- kill → fault latched: to the supervisor's WATCHDOG event (its time is the tick's): the link is
  lost once no state came for the gap the emulator declares in its CONFIG (0.1 s);
- the link's round trip and the rate over the last second before the kill.

Host loss (``--host-trials``): a free-running emulator in this process, the loop armed in a forked
process of its own; SIGKILL of that process, and from the instant before ``os.kill`` to the
device's watchdog trip, the instant its drives apply zero torque (T_dev = 20 ms, measured on the
device's wall-locked clock; the goal is ≤ 25 ms). ``--load N`` runs N CPU-bound processes beside
it all: the device side must still trip.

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
from exoffc_core.hardware.emulator.device import Emulator
from exoffc_core.realtime import LOOP_PRIORITY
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
    loop = build_loop(LoopConfig(hardware=f"127.0.0.1:{port}", history_seconds=2.0, realtime_priority=LOOP_PRIORITY))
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
        quality = (loop.status().link or {}).get("quality") or {}  # the loop thread's copy: the meter is its own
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
        "latency_ms": quality.get("latency_ms", float("nan")),
        "rate_hz": quality.get("rate_hz", float("nan")),
    }


def _host(port: int, run_s: float, conn) -> None:
    loop = build_loop(LoopConfig(hardware=f"127.0.0.1:{port}", history_seconds=2.0, realtime_priority=LOOP_PRIORITY))
    loop.start()
    time.sleep(0.1)
    armed = loop.submit(C.Arm()).result(2.0)
    time.sleep(run_s)
    conn.send(bool(armed.accepted and loop.armed))
    time.sleep(60.0)  # until the SIGKILL


def host_trial(run_s: float) -> dict:
    """The loop's process killed while armed: kill → the device's drives at zero torque [ms]."""
    trips: list[float] = []
    with Emulator(port=0) as emu:
        trip = emu._trip

        def timed_trip() -> None:
            trips.append(time.monotonic())
            trip()

        emu._trip = timed_trip  # type: ignore[method-assign]
        ctx = mp.get_context("fork")
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_host, args=(emu.port, run_s, child), daemon=True)
        proc.start()
        try:
            if not parent.poll(60.0) or not parent.recv():
                return {"error": "not armed"}
            torque_before = any(abs(x) > 0.0 for x in emu.applied_tau)
            trips.clear()
            t_kill = time.monotonic()
            os.kill(proc.pid, signal.SIGKILL)
            deadline = t_kill + 1.0
            while not trips and time.monotonic() < deadline:
                time.sleep(0.0002)
            zero_after = all(x == 0.0 for x in emu.applied_tau)
        finally:
            if proc.is_alive():
                proc.kill()
            proc.join(2.0)
    return {"device_zero_ms": (trips[0] - t_kill) * 1e3 if trips else float("nan"),
            "torque_before": torque_before, "zero_after": zero_after}  # fmt: skip


def _spin() -> None:
    while True:
        pass


def report(results: list[dict], rows: tuple) -> None:
    for key, label in rows:
        x = np.array([r[key] for r in results], dtype=float)
        x = x[np.isfinite(x)]
        if x.size:
            print(f"{label:34s} n={x.size:3d}  median {np.median(x):7.2f}  p90 {np.percentile(x, 90):7.2f}  "
                  f"max {x.max():7.2f}  min {x.min():7.2f}")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--host-trials", type=int, default=20)
    p.add_argument("--run", type=float, default=0.8, help="seconds armed before the kill (≥ the 0.5 s ramp)")
    p.add_argument("--load", type=int, default=0, help="CPU-bound processes beside it all")
    a = p.parse_args()
    hogs = [mp.get_context("fork").Process(target=_spin, daemon=True) for _ in range(a.load)]
    for h in hogs:
        h.start()
    try:
        device_loss(a)
        host_loss(a)
    finally:
        for h in hogs:
            h.terminate()
    print(f"({a.load} CPU-bound processes beside it)")


def host_loss(a) -> None:
    results, errors = [], []
    for _ in range(a.host_trials):
        r = host_trial(a.run)
        (errors if "error" in r else results).append(r)
    print(
        f"host trials: {len(results)} measured, {len(errors)} not armed; torque flowing before every kill: "
        f"{all(r['torque_before'] for r in results)}, zero after every one: {all(r['zero_after'] for r in results)}"
    )
    report(results, (("device_zero_ms", "host kill -> device zero torque [ms]"),))


def device_loss(a) -> None:
    results, errors = [], []
    t0 = time.monotonic()
    for i in range(a.trials):
        r = trial(a.run)
        (errors if "error" in r else results).append(r)
        if (i + 1) % 10 == 0:
            print(f"  {i + 1}/{a.trials} trials ({time.monotonic() - t0:.0f} s)", flush=True)
    print(f"trials: {len(results)} measured, {len(errors)} not armed {[e['error'] for e in errors][:3]}")
    report(
        results,
        (
            ("zero_ms", "kill -> zero torque [ms]"),
            ("latched_ms", "kill -> WATCHDOG latched [ms]"),
            ("latency_ms", "round trip before the kill [ms]"),
            ("rate_hz", "state rate before [Hz]"),
        ),
    )


if __name__ == "__main__":
    main()
