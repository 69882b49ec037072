"""Arm benchmark: the README's two-terminal hardware workflow, Arm and hold, N tries (issue 17, item 9).

Run: ``python benchmarks/bench_arm.py [--tries 10] [--hold 60] [--load 2]``.

Each try starts ``exoffc emulate`` as the README's terminal 1 does (free-running, normal priority,
its default CONFIG), and the control loop as ``exoffc serve --hardware`` does: the default
preset's ``LoopConfig`` in a loop process of its own (``ProcessClient``, SCHED_FIFO when granted).
A reader thread in this process polls the telemetry at the dashboard's frame rate (2 s of history,
30 Hz) and the status at 1 Hz, as the dashboard's plots and panels do. It arms 0.3 s after the link
opens and watches for ``--hold`` seconds. ``--load N`` runs N CPU-bound processes beside it all along.

Printed per try: Arm taken or why not; held, or when it tripped and the loop's fault text; the
late states the host rode through (STALE: zero torque, nothing latched), the loop's own stalls
(LOOP_STALL), the longest gap in the device's state stream and the emulator's own watchdog trips.
Figures are reported, never asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import socket
import subprocess
import sys
import threading
import time

from exoffc_core.presets.apply import loop_config
from exoffc_core.presets.store import PresetStore
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.process import ProcessClient

FRAME_HZ = 30.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def emulator() -> tuple[subprocess.Popen, str]:
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "exoffc_core.cli.main", "emulate", "--port", str(port)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            bufsize=1)  # fmt: skip
    line = proc.stdout.readline()  # type: ignore[union-attr]
    if "listening" not in line:
        raise RuntimeError(f"exoffc emulate did not start: {line!r}")
    return proc, f"127.0.0.1:{port}"


def emulator_status(proc: subprocess.Popen) -> dict:
    proc.stdin.write("status\n")  # type: ignore[union-attr]
    proc.stdin.flush()  # type: ignore[union-attr]
    return json.loads(proc.stdout.readline())  # type: ignore[union-attr]


def dashboard_reader(client: ProcessClient, stop: threading.Event) -> None:
    k = 0
    while not stop.wait(1.0 / FRAME_HZ):
        client.history(2.0)
        k += 1
        if k % int(FRAME_HZ) == 0:
            client.query("status")


def one_try(base, hold: float) -> dict:
    proc, address = emulator()
    client = None
    try:
        client = ProcessClient(dataclasses.replace(base, hardware=address))
        stop = threading.Event()
        reader = threading.Thread(target=dashboard_reader, args=(client, stop), daemon=True)
        reader.start()
        time.sleep(0.3)
        trips_before = len(emulator_status(proc)["watchdog_trips"])  # the connect's: the loop process was compiling
        result = client.submit(C.Arm())
        out: dict = {"accepted": result.accepted, "reason": result.reason, "tripped_s": None, "fault": None}
        t0 = time.monotonic()
        while result.accepted and time.monotonic() - t0 < hold:
            time.sleep(0.1)
            st = client.query("status")
            if not st.armed:  # type: ignore[attr-defined]
                out["tripped_s"], out["fault"] = time.monotonic() - t0, st.fault  # type: ignore[attr-defined]
                break
        stop.set()
        reader.join(2.0)
        st = client.query("status")
        counts = st.safety.event_counts  # type: ignore[attr-defined]
        link = st.link or {}  # type: ignore[attr-defined]
        out.update(stale=counts.get("STALE", 0), loop_stalls=counts.get("LOOP_STALL", 0),
                   longest_gap_ms=(link.get("gaps") or {}).get("longest_ever_ms", float("nan")),
                   gaps_over_10ms=(link.get("gaps") or {}).get("count", 0),
                   device_trips=len(emulator_status(proc)["watchdog_trips"]) - trips_before)  # fmt: skip
        return out
    finally:
        if client is not None:
            client.close()
        proc.terminate()
        proc.wait(5)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tries", type=int, default=10)
    p.add_argument("--hold", type=float, default=60.0, help="seconds armed that count as held")
    p.add_argument("--load", type=int, default=0, help="CPU-bound processes beside it")
    a = p.parse_args()
    config, _ = loop_config(PresetStore().load("default"))
    hogs = [mp.Process(target=_spin, daemon=True) for _ in range(a.load)]
    for h in hogs:
        h.start()
    held = 0
    try:
        for i in range(a.tries):
            r = one_try(config, a.hold)
            ok = r["accepted"] and r["tripped_s"] is None
            held += ok
            what = ("held" if ok else f"tripped after {r['tripped_s']:.2f} s: {r['fault']}") if r["accepted"] \
                else f"Arm refused: {r['reason']}"  # fmt: skip
            print(f"try {i + 1}/{a.tries}: {what}; STALE {r['stale']}, LOOP_STALL {r['loop_stalls']}, "
                  f"state gaps over 10 ms in the last minute {r['gaps_over_10ms']}, longest gap "
                  f"{r['longest_gap_ms']:.1f} ms, device watchdog trips after Arm {r['device_trips']}",
                  flush=True)  # fmt: skip
    finally:
        for h in hogs:
            h.terminate()
    print(f"Arm held for {a.hold:g} s in {held} of {a.tries} tries ({a.load} CPU-bound processes beside it)")


def _spin() -> None:
    while True:
        pass


if __name__ == "__main__":
    main()
