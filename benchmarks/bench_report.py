"""Report and export benchmark: a recorded session of ``--minutes`` (the dashboard's recording, on a fast clock),
then ``exoffc report --pdf`` and ``exoffc export`` to C3D, .mot and CSV, each in a process of its own: wall time
and peak memory (the child's maximum resident set).

Run: ``python benchmarks/bench_report.py [--minutes 10] [--browser /usr/bin/chromium]``. Figures are reported,
never asserted. The recording's rows are mapped from the file, so the report's memory is the per-cycle
figures, the first and last minute's rows and the figures' drawing; an export holds the columns it writes.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from exoffc_core.control.gains import FieldGains
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.loop_recording import LoopRecording
from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop
from exoffc_core.runtime.recording_file import load_recording


def record(folder: Path, minutes: float) -> float:
    """A session of ``minutes`` with the natural preset's gains, a note every minute; the wall time it took [s]."""
    cfg = LoopConfig(gains=FieldGains.natural(), path=PathChoice(reference="whole_step"), history_seconds=30.0)
    loop = build_loop(cfg, clock=FakeClock())
    client = InThreadClient(loop, start=False)
    t0 = time.perf_counter()
    rec = LoopRecording(client, folder, "session", {"preset": {"name": "bench", "patient_id": "B001"}},
                        poll_interval=0.01).start()  # fmt: skip
    for minute in range(int(minutes)):
        for _ in range(12):
            loop.run_for(5.0)
            time.sleep(0.001)  # the recording's thread reads the ring (it holds 30 s)
        loop.submit(C.Note(text=f"minute {minute + 1}"))
    rec.stop()
    return time.perf_counter() - t0


def child(args: list[str]) -> tuple[float, float]:
    """Run ``exoffc ARGS`` in a process of its own: (wall [s], its peak resident memory [MB], by ``os.wait4``)."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "exoffc_core.cli.main", *args], stdout=subprocess.DEVNULL,
                                stderr=err)  # fmt: skip
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            err.seek(0)
            sys.exit(f"exoffc {' '.join(args)} failed: {err.read().decode()}")
    return wall, usage.ru_maxrss / 1024.0  # Linux: kB


def main(minutes: float, browser: str | None) -> None:
    with tempfile.TemporaryDirectory(prefix="exoffc-bench-report-") as tmp:
        folder = Path(tmp) / "session"
        folder.mkdir()
        took = record(folder, minutes)
        rec = load_recording(folder)
        size = (folder / "session.rows").stat().st_size
        print(f"recorded {minutes:g} min: {len(rec.rows)} rows, {size / 1e6:.1f} MB of rows, "
              f"{rec.meta['dropped_rows']} dropped, {len(rec.events)} events, in {took:.1f} s wall")  # fmt: skip
        baseline = child(["--help"])
        print(f"  exoffc --help (the interpreter and imports)   {baseline[0]:6.1f} s   peak {baseline[1]:6.0f} MB")
        runs = [("report (HTML)", ["report", str(folder), "--out", str(Path(tmp) / "r.html")])]
        if browser or shutil.which("chromium"):
            runs.append(("report --pdf", ["report", str(folder), "--out", str(Path(tmp) / "p.html"), "--pdf",
                                          "--browser", browser or shutil.which("chromium") or ""]))  # fmt: skip
        for fmt in ("mot", "csv", "c3d"):
            runs.append((f"export {fmt}", ["export", str(folder), "--format", fmt,
                                           "--out", str(Path(tmp) / f"e.{fmt}")]))  # fmt: skip
        for name, args in runs:
            wall, peak = child(args)
            out = Path(args[args.index("--out") + 1])
            print(f"  exoffc {name:<38} {wall:6.1f} s   peak {peak:6.0f} MB   ({out.stat().st_size / 1e6:.1f} MB)")
    print(
        f"(peak memory: each command's own maximum resident set; rows {size / minutes / 1e6:.1f} MB a minute; "
        f"{os.cpu_count()} CPUs)"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="length of the recorded session [min]")
    parser.add_argument("--browser", default=None, help="the Chromium to print the PDF with (default: on the PATH)")
    args = parser.parse_args()
    if not args.minutes >= 1:
        sys.exit("--minutes must be ≥ 1")
    main(args.minutes, args.browser)
