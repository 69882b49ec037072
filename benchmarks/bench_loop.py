"""Loop benchmark: period error of the 1 kHz loop in-thread and in its own process, the fast clock, the speed factor.

Run: ``python benchmarks/bench_loop.py [--seconds 60]``.

(c) repeats (b) with the session recorded as the dashboard records it by default (``LoopRecording`` in the
parent process), and prints what the recording wrote.

For each transport the loop runs at 1 kHz for ``--seconds`` while a reader polls ``latest()``
and ``history(5.0)`` at 30 Hz, as the dashboard does. The rows the reader gets are merged by
tick number, so the figures cover every tick of the run (a gap would be reported as dropped
rows). From the telemetry columns ``period`` and ``period_error`` it prints p50 / p99 / p99.9 /
max period error, the ticks whose period exceeded the nominal one by more than 5 ms, the loop's
overrun count and the CPU it used. Figures are reported, never asserted (the targets for the
separate process: p99 period error ≤ 0.5 ms and no tick later than 5 ms).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from exoffc_core.runtime.loop import FakeClock, MonotonicClock
from exoffc_core.runtime.loop_recording import LoopRecording
from exoffc_core.runtime.process import InThreadClient, LoopConfig, ProcessClient, build_loop
from exoffc_core.runtime.recording_file import load_recording
from exoffc_core.runtime.telemetry import column

try:  # optional: used when installed, never required
    import psutil  # type: ignore[import-not-found]
except ImportError:
    psutil = None

READER_HZ = 30.0
LATE_S = 0.005
BROWSERS = ("chrome", "chromium", "firefox", "msedge", "opera", "brave", "safari", "epiphany", "webkit")
CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


# -- CPU time -------------------------------------------------------------------------------------


def _proc_stat_cpu(path: str) -> float | None:
    """utime + stime [s] from a /proc/<pid>/stat or /proc/<pid>/task/<tid>/stat file."""
    try:
        with open(path) as f:
            text = f.read()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "; comm may hold spaces
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # fields 14 and 15 of stat(5)


def process_cpu(pid: int) -> float | None:
    """CPU time [s] (user + system) of process ``pid``, all threads."""
    if psutil is not None:
        try:
            t = psutil.Process(pid).cpu_times()
            return t.user + t.system
        except psutil.Error:
            return None
    if pid == os.getpid():
        t = os.times()
        return t.user + t.system
    return _proc_stat_cpu(f"/proc/{pid}/stat")


def thread_cpus(pid: int) -> dict[int, float]:
    """CPU time [s] per thread id of process ``pid`` (Linux /proc; empty elsewhere)."""
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        cpu = _proc_stat_cpu(f"/proc/{pid}/task/{tid}/stat")
        if cpu is not None:
            out[int(tid)] = cpu
    return out


# -- reading the run ------------------------------------------------------------------------------


class Collector:
    """Merges the overlapping history windows a reader polls into one array of every tick, in order."""

    def __init__(self) -> None:
        self.chunks: list[np.ndarray] = []
        self.last_tick = -1.0
        self.dropped = 0

    def add(self, rows: np.ndarray) -> None:
        if len(rows) == 0:
            return
        new = rows[column(rows, "tick") > self.last_tick]
        if len(new) == 0:
            return
        first = column(new, "tick")[0]
        if self.last_tick >= 0 and first != self.last_tick + 1:
            self.dropped += int(first - self.last_tick - 1)
        self.chunks.append(new)
        self.last_tick = column(new, "tick")[-1]

    def rows(self) -> np.ndarray:
        return np.concatenate(self.chunks) if self.chunks else np.empty((0, 0))


def poll(client, seconds: float, collector: Collector) -> list[float]:
    """Poll latest() + history(5.0) at READER_HZ for ``seconds``; the reader's read times [s]."""
    read_times = []
    period = 1.0 / READER_HZ
    start = time.monotonic()
    deadline = start
    while True:
        t0 = time.perf_counter()
        client.latest()
        rows = client.history(5.0)
        read_times.append(time.perf_counter() - t0)
        collector.add(rows)
        deadline += period
        if deadline - start > seconds:
            return read_times
        rest = deadline - time.monotonic()
        if rest > 0:
            time.sleep(rest)


def report(
    title: str, rows: np.ndarray, dropped: int, wall: float, cpu: dict[str, float], read_times: list[float]
) -> None:
    period = column(rows, "period")
    err = column(rows, "period_error")
    ok = np.isfinite(err)
    err_ms, period_ms = err[ok] * 1e3, period[ok] * 1e3
    p50, p99, p999 = np.percentile(err_ms, [50, 99, 99.9])
    late = int(np.count_nonzero(err[ok] > LATE_S))
    overruns = int(column(rows, "overruns")[-1])
    reads = np.array(read_times) * 1e3
    print(f"\n== {title}")
    print(f"  ticks measured            {ok.sum():8d}  over {wall:.1f} s wall  (rows dropped by the reader: {dropped})")
    print(f"  period                    p50 {np.median(period_ms):.4f} ms   mean {period_ms.mean():.4f} ms")
    print(f"  period error [ms]         p50 {p50:+.4f}   p99 {p99:+.4f}   p99.9 {p999:+.4f}   max {err_ms.max():+.4f}")
    print(f"                            min {err_ms.min():+.4f}   |err| p99 {np.percentile(np.abs(err_ms), 99):.4f}")
    print(f"  ticks later than 5 ms     {late:8d}   (period − nominal > 5 ms)")
    print(f"  overruns (loop's count)   {overruns:8d}   (ticks that started > 1 period late; deadline reset)")
    for name, value in cpu.items():
        print(f"  CPU, % of one core        {value:8.1f}   {name}")
    print(
        f"  reader latest()+history(5.0)   p50 {np.median(reads):.2f} ms   max {reads.max():.2f} ms  "
        f"({len(reads)} polls)"
    )


# -- the benchmarks -------------------------------------------------------------------------------


def bench_in_thread(seconds: float) -> None:
    client = InThreadClient(build_loop(LoopConfig()))
    try:
        # The loop thread's id, to read its own CPU time; private, but this is a benchmark.
        tid = client.loop._thread.native_id  # type: ignore[union-attr]
        pid = os.getpid()
        cpu0, th0, t0 = process_cpu(pid), thread_cpus(pid).get(tid), time.monotonic()
        collector = Collector()
        read_times = poll(client, seconds, collector)
        cpu1, th1, wall = process_cpu(pid), thread_cpus(pid).get(tid), time.monotonic() - t0
    finally:
        client.close()
    collector.add(client.history(5.0))
    cpu = {"whole process (loop thread + 30 Hz reader)": 100.0 * (cpu1 - cpu0) / wall}
    if th0 is not None and th1 is not None:
        cpu["loop thread alone (/proc task stat)"] = 100.0 * (th1 - th0) / wall
    report(f"(a) in-thread: InThreadClient, 1 kHz, {seconds:g} s, reader at 30 Hz", collector.rows(),
           collector.dropped, wall, cpu, read_times)  # fmt: skip


def bench_process(seconds: float, record: bool = False) -> None:
    """(b) the loop in its own process; with ``record``, (c): the session recorded meanwhile, as the dashboard
    does by default (``LoopRecording`` in this process reading the shared ring and the event journal)."""
    with ProcessClient(LoopConfig()) as client, tempfile.TemporaryDirectory() as folder:
        pid = client.process.pid
        wait_first(client.latest)
        recording = LoopRecording(client, Path(folder), "session").start() if record else None
        here0 = process_cpu(os.getpid())
        cpu0, th0, t0 = process_cpu(pid), thread_cpus(pid), time.monotonic()
        collector = Collector()
        read_times = poll(client, seconds, collector)
        cpu1, th1, wall = process_cpu(pid), thread_cpus(pid), time.monotonic() - t0
        here1 = process_cpu(os.getpid())
        collector.add(client.history(5.0))
        recorded = ""
        if recording is not None:
            recording.stop()
            got = load_recording(Path(folder))
            ticks = got.column("tick")
            gaps = int(np.count_nonzero(np.diff(ticks) != 1.0))
            size = got.paths.rows.stat().st_size
            recorded = (f"  recording                 {len(ticks)} rows ({size / 1e6:.1f} MB, "
                        f"{size / wall * 3600 / 1e9:.2f} GB per hour), "
                        f"{got.meta['dropped_rows']} dropped, {gaps} gaps in the ticks")  # fmt: skip
    cpu = {"loop process, all threads (loop + command relay)": 100.0 * (cpu1 - cpu0) / wall,
           "this process (the 30 Hz reader" + (" and the recording)" if record else ")"):
           100.0 * (here1 - here0) / wall}  # fmt: skip
    per_thread = sorted(((th1[t] - th0[t]) / wall * 100.0 for t in th1 if t in th0), reverse=True)
    if per_thread:
        cpu["loop process, busiest thread"] = per_thread[0]
    if len(per_thread) > 1:
        cpu["loop process, second thread"] = per_thread[1]
    title = "(c) recorded" if record else "(b)"
    report(f"{title} own process: ProcessClient (loop thread asks for SCHED_FIFO 50), 1 kHz, {seconds:g} s, "
           "reader at 30 Hz in the parent" + (", the session recorded from the parent" if record else ""),
           collector.rows(), collector.dropped, wall, cpu, read_times)  # fmt: skip
    if recorded:
        print(recorded)


def bench_baseline(seconds: float) -> None:
    """What this machine allows at all: an empty 1 kHz loop with the same sleep-then-spin scheduling."""
    print(f"\n== baseline: an empty 1 kHz loop (MonotonicClock scheduling, no work), {seconds:g} s each")
    for realtime in (False, True):
        if realtime:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
            except (AttributeError, PermissionError, OSError) as exc:
                print(f"  SCHED_FIFO refused ({exc})")
                continue
        # Same bookkeeping as ControlLoop._run: a tick more than one period late resets the deadline
        # (no catch-up burst), and the figure is the period error of each tick, as for the loop.
        clock, errors = MonotonicClock(), []
        deadline = last = clock.now()
        for _ in range(int(seconds * 1000)):
            deadline += 0.001
            now = clock.now()
            if now > deadline + 0.001:
                deadline = now
            clock.sleep_until(deadline)
            t = clock.now()
            errors.append(t - last - 0.001)
            last = t
        late = errors[1:]
        if realtime:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        ms = np.array(late) * 1e3
        print(
            f"  {'SCHED_FIFO 50' if realtime else 'normal priority':15s}  "
            f"period error p99 {np.percentile(ms, 99):.3f} ms   "
            f"p99.9 {np.percentile(ms, 99.9):.3f} ms   max {ms.max():.2f} ms   "
            f"ticks later than 5 ms {int((ms > 5).sum())}"
        )


def bench_fast_clock(sim_seconds: float = 10.0) -> None:
    loop = build_loop(LoopConfig(), clock=FakeClock())
    t0 = time.perf_counter()
    loop.run_for(sim_seconds)
    wall = time.perf_counter() - t0
    sim = loop.latest().t + loop.period
    print("\n== fast clock: build_loop(cfg, clock=FakeClock()).run_for(10.0)")
    print(f"  {sim:.3f} simulated s in {wall:.3f} wall s  →  {sim / wall:.2f} simulated s per wall s"
          f"  ({loop.tick_count / wall:.0f} ticks/s)")  # fmt: skip


def bench_speed_factor(factors: tuple[float, ...] = (0.5, 5.0), seconds: float = 5.0) -> None:
    print(f"\n== speed factor: ProcessClient(LoopConfig(speed_factor=f)), {seconds:g} s wall each")
    for factor in factors:
        with ProcessClient(LoopConfig(speed_factor=factor)) as client:
            first = wait_first(client.latest)
            w0 = time.monotonic()
            time.sleep(seconds)
            last = client.latest()
            w1 = time.monotonic()
            overruns = int(last.overruns)
        by_clock = (last.t - first.t) / (w1 - w0)
        print(f"  requested {factor:4.1f}×   achieved (telemetry speed_factor, last value) {last.speed_factor:6.3f}×"
              f"   sim Δt / wall Δt over the run {by_clock:6.3f}×   overruns {overruns}")  # fmt: skip


def wait_first(get: Callable[[], object], timeout: float = 30.0):
    deadline = time.monotonic() + timeout
    while (value := get()) is None:
        if time.monotonic() > deadline:
            raise RuntimeError("no telemetry from the loop")
        time.sleep(0.001)
    return value


def rendering_browsers() -> list[str]:
    """Names of running processes that look like a rendering browser (Linux /proc)."""
    found = []
    for pid in os.listdir("/proc") if os.path.isdir("/proc") else []:
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/comm") as f:
                comm = f.read().strip().lower()
        except OSError:
            continue
        if any(b in comm for b in BROWSERS):
            found.append(f"{comm} (pid {pid})")
    return found


def main(seconds: float = 60.0) -> None:
    browsers = rendering_browsers()
    if browsers:
        print("WARNING: a rendering browser was running during this benchmark (report only): " + ", ".join(browsers))
    else:
        print("No rendering browser was running on this machine during this benchmark (checked /proc); "
              "no websocket clients either.")  # fmt: skip
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    print(f"machine: {platform.platform()}, Python {platform.python_version()}, {os.cpu_count()} CPUs, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; CPU time from "
          f"{'psutil' if psutil else 'os.times / /proc stat'}")  # fmt: skip
    bench_baseline(min(seconds, 20.0))
    bench_in_thread(seconds)
    bench_process(seconds)
    bench_process(seconds, record=True)
    bench_fast_clock()
    bench_speed_factor()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="length of each 1 kHz run [s] (default 60)")
    args = parser.parse_args()
    if args.seconds <= 0:
        sys.exit("--seconds must be > 0")
    main(args.seconds)
