"""``exoffc emulate``: the simulated leg behind the hardware protocol, as a separate process a link can drive."""

from __future__ import annotations

import re
import signal
import subprocess
import sys

import numpy as np

from exoffc_core.hardware_link import HardwareLink


def test_emulate_serves_a_link_over_udp_and_stops_on_sigterm() -> None:
    proc = subprocess.Popen([sys.executable, "-m", "app.main", "emulate", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        line = proc.stdout.readline()
        m = re.search(r"udp://127\.0\.0\.1:(\d+)", line)
        assert m, f"the emulator announces its port, got {line!r}"
        link = HardwareLink("127.0.0.1", int(m.group(1)), timeout=0.05)
        try:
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
        if proc.poll() is None:
            proc.kill()
            proc.wait()
