"""``exoffc emulate``: the simulated leg behind the hardware protocol as a separate process a link can drive,
with fault commands typed on its stdin."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from exoffc_core.hardware import protocol as hp
from exoffc_core.hardware.emulator.cli import fault_command
from exoffc_core.hardware.emulator.faults import FaultInjection
from exoffc_core.hardware.link import HardwareLink

LISTENING = re.compile(r"exoffc emulator listening on udp://127\.0\.0\.1:(\d+)")


def start(*args: str) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen([sys.executable, "-m", "exoffc_app.main", "emulate", "--port", "0", *args],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            bufsize=1)  # fmt: skip
    line = proc.stdout.readline()
    m = LISTENING.search(line)
    assert m, f"the emulator announces its port, got {line!r} (stderr {proc.stderr.read() if proc.poll() else ''!r})"
    return proc, int(m.group(1))


def say(proc: subprocess.Popen, line: str) -> str:
    """Type one command on the emulator's stdin; its one-line answer."""
    proc.stdin.write(line + "\n")
    proc.stdin.flush()
    return proc.stdout.readline().strip()


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(10)


def drive(link: HardwareLink, ticks: int, tau=(0.0, 0.0)) -> None:
    t0 = time.monotonic()
    for k in range(ticks):
        link.apply(np.asarray(tau, dtype=float))
        link.read()
        time.sleep(max(0.0, t0 + (k + 1) * link.period - time.monotonic()))


def test_emulate_serves_a_link_over_udp_and_stops_on_sigterm() -> None:
    proc, port = start("--lockstep")
    try:
        link = HardwareLink("127.0.0.1", port, timeout=0.05)
        try:
            assert link.device_config.mode == "lockstep"
            first = link.read()
            for _ in range(20):
                link.apply(np.zeros(2))
            later = link.read()
            assert np.all(np.isfinite(later.q)) and later.t > first.t
            assert link.counters["accepted"] >= 20 and link.counters["crc"] == 0
        finally:
            link.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        stop(proc)


def test_stdin_fault_commands_reach_a_running_free_running_emulator() -> None:
    proc, port = start("--joint-order", "knee,hip", "--signs", "-1,1", "--offsets-deg", "180,0")
    try:
        link = HardwareLink("127.0.0.1", port)
        cfg = link.device_config
        assert cfg.mode == "free-running" and cfg.joint_order == ("knee", "hip") and cfg.signs == (-1, 1)
        assert cfg.offsets[0] == pytest.approx(math.pi)
        q_min, q_max, _ = cfg.formulation_limits()
        assert np.allclose(np.degrees(q_min), [90, 0]) and np.allclose(np.degrees(q_max), [270, 120])
        assert 1.0 < link.read().q[0] < 4.0 and 0.0 < link.read().q[1] < 1.0  # mapped back: hip ~170, knee ~25 deg
        drive(link, 50)

        assert say(proc, "corrupt_pct=30 seed=7").startswith("ok corrupt_pct=30.0")
        drive(link, 200)
        assert link.counters["crc"] > 0
        assert say(proc, "clear").startswith("ok clear")

        assert say(proc, "nan=true").startswith("ok nan=True")
        deadline = time.monotonic() + 2.0
        while not np.all(np.isnan(link.read().q)) and time.monotonic() < deadline:
            drive(link, 1)
        assert np.all(np.isnan(link.read().q)) and link.read().faults & hp.FAULT_ENCODER
        assert say(proc, "clear").startswith("ok")

        assert say(proc, "drop_pct=150").startswith("error:")  # validated, and the emulator runs on
        assert say(proc, "bogus=1").startswith("error:")
        assert say(proc, "silent=maybe").startswith("error:")
        status = json.loads(say(proc, "status"))
        assert status["mode"] == "free-running" and status["session_id"] == link.session_id
        assert status["counters"]["corrupted"] > 0

        assert say(proc, "silent=true").startswith("ok silent=True")
        deadline = time.monotonic() + 2.0
        while not link.stale() and time.monotonic() < deadline:
            drive(link, 1)
        assert link.stale()
        assert say(proc, "silent=false").startswith("ok")

        proc.stdin.close()  # end of stdin does not stop the emulator
        time.sleep(0.2)
        assert proc.poll() is None
        n = link.counters["accepted"]
        deadline = time.monotonic() + 2.0
        while link.counters["accepted"] <= n + 10 and time.monotonic() < deadline:
            drive(link, 1)
        assert link.counters["accepted"] > n + 10
        link.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        stop(proc)


def test_die_on_stdin_stops_the_emulator() -> None:
    proc, port = start()
    try:
        link = HardwareLink("127.0.0.1", port)
        assert say(proc, "die").startswith("ok die")
        assert proc.wait(timeout=10) == 0
        deadline = time.monotonic() + 2.0
        while not link.stale() and time.monotonic() < deadline:
            drive(link, 1)  # never raises, however dead the device
        assert link.stale()
        link.close()
    finally:
        stop(proc)


def test_bad_options_are_refused() -> None:
    for args in (["--signs", "2,1"], ["--joint-order", "hip,hip"], ["--offsets-deg", "1"], ["--drop-pct", "101"],
                 ["--realtime-priority", "0"], ["--realtime-priority", "100"]):  # fmt: skip
        r = subprocess.run([sys.executable, "-m", "exoffc_app.main", "emulate", *args], capture_output=True, text=True,
                           check=False, timeout=60, stdin=subprocess.DEVNULL)  # fmt: skip
        assert r.returncode == 2 and "error" in r.stderr, (args, r.stderr)


def test_realtime_priority_reaches_every_thread_of_the_device_or_is_refused_aloud() -> None:
    """``--realtime-priority``: every thread of the emulator (the device's, the command reader's, those its
    libraries started at import) runs at it; where the system refuses it (no root, no CAP_SYS_NICE) the
    emulator says so and serves anyway."""
    proc, port = start("--realtime-priority", "30")
    try:
        link = HardwareLink("127.0.0.1", port)
        drive(link, 5)  # the device answers
        threads = [int(t) for t in os.listdir(f"/proc/{proc.pid}/task")]
        policies = {t: os.sched_getscheduler(t) for t in threads}
        assert len(threads) >= 3, "the main thread, the device's and the command reader's"
        if all(p == os.SCHED_FIFO for p in policies.values()):
            assert {os.sched_getparam(t).sched_priority for t in threads} == {30}
        else:
            say(proc, "die")
            proc.wait(timeout=10)
            assert "real-time priority refused" in proc.stderr.read(), policies
        link.close()
    finally:
        stop(proc)


def test_fault_command_parses_one_line() -> None:
    base = FaultInjection(seed=3)
    new, ack = fault_command("drop_pct=20 freeze=on", base)
    assert new is not None and new.drop_pct == 20.0 and new.freeze and ack == "ok drop_pct=20.0 freeze=True"
    assert fault_command("   ", base) == (None, "")
    assert fault_command("clear", new)[0] == FaultInjection(seed=3)
    assert fault_command("die", base)[0].die
    assert fault_command("help", base)[0] is None
    for bad in ("drop_pct", "drop_pct=x", "delay_s=-1", "nope=1", "nan=2"):
        new, ack = fault_command(bad, base)
        assert new is None and ack.startswith("error:"), bad
