"""The device watchdog against a killed HOST process: a subprocess runs a ``HardwareLink`` commanding torque
to a free-running ``Emulator`` of this process, then gets SIGKILL. The device must zero its torque
within T_dev + one period on its own clock, latch FAULT_COMMAND_TIMEOUT, and give torque back only
after a fresh enable edge. Figures are on the device clock; nothing here asserts wall-clock time.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
import time

import pytest

from exoffc_core.hardware import device_config as dc
from exoffc_core.hardware import protocol as hp
from exoffc_core.hardware.emulator.device import Emulator

TAU = (5.0, -3.0)
HOST = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from exoffc_core.hardware import device_config as dc
    from exoffc_core.hardware import protocol as hp
    from exoffc_core.hardware.link import HardwareLink

    link = HardwareLink("127.0.0.1", int(sys.argv[1]))
    print("connected", link.session_id, flush=True)
    t0, k = time.monotonic(), 0
    while True:
        if link.read().status & hp.STATUS_STOP_LATCHED:
            link.heartbeat()  # as an operator's re-arm would: enable low first
        link.apply(np.array([5.0, -3.0]))
        k += 1
        if k == 300:
            print("running", flush=True)
        time.sleep(max(0.0, t0 + k * link.period - time.monotonic()))
    """
)

pytestmark = pytest.mark.realtime


def until(cond, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.0005)
    return cond()


class RawHost:
    """A host that sends hand-made frames (to control every enable edge)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.device = ("127.0.0.1", port)
        self.session = dc.new_session_id()
        self.seq = 0
        self.sock.sendto(dc.encode_hello(dc.HelloFrame(self.session, time.monotonic_ns() // 1000, 1000.0)), self.device)

    def send(self, enable: bool) -> None:
        frame = hp.CommandFrame(self.session, self.seq, time.monotonic_ns() // 1000, TAU, enable=enable)
        self.sock.sendto(hp.encode_command(frame), self.device)
        self.seq += 1

    def close(self) -> None:
        self.sock.close()


def test_killed_host_process_trips_the_device_watchdog_within_t_dev_plus_one_period(record_property) -> None:
    emu = Emulator(port=0)  # free-running
    proc = subprocess.Popen([sys.executable, "-c", HOST, str(emu.port)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert proc.stdout.readline().startswith("connected"), proc.stderr.read() if proc.poll() else ""
        assert proc.stdout.readline().strip() == "running"
        assert until(lambda: emu.enabled and emu.applied_tau == TAU), emu.status()
        trips = len(emu.watchdog_trips)
        proc.kill()  # SIGKILL: the host cannot send anything more, not even a zero torque
        proc.wait(10)
        assert until(lambda: len(emu.watchdog_trips) > trips)
        last_valid_us, trip_us = emu.watchdog_trips[-1]
        period_us = round(emu.period * 1e6)
        timeout_us = round(hp.DEVICE_COMMAND_TIMEOUT * 1e6)
        print(f"\nkilled host: device watchdog tripped {trip_us - last_valid_us} us after the last valid command "
              f"(device clock; limit {timeout_us + period_us} us)")  # fmt: skip
        record_property("watchdog_trip_after_us", trip_us - last_valid_us)
        assert timeout_us < trip_us - last_valid_us <= timeout_us + period_us
        assert emu.applied_tau == (0.0, 0.0) and not emu.enabled and emu.latched
        assert emu.fault_bits & hp.FAULT_COMMAND_TIMEOUT
        t = emu.ticks
        assert until(lambda: emu.ticks > t + 5)
        assert emu.applied_tau == (0.0, 0.0) and len(emu.watchdog_trips) == trips + 1  # stays off, tripped once

        for _attempt in range(5):  # an attempt in which this test paused > 20 ms itself does not count
            host = RawHost(emu.port)
            try:
                assert until(lambda h=host: emu.session_id == h.session)
                n = len(emu.watchdog_trips)
                commands = emu.counters["command"]
                host.send(enable=True)  # enable high, without the low half of an edge
                assert until(lambda c=commands: emu.counters["command"] > c)
                t = emu.ticks
                assert until(lambda t=t: emu.ticks >= t + 3)
                refused = not emu.enabled and emu.applied_tau == (0.0, 0.0) and emu.latched
                host.send(enable=False)  # the low half: clears the latch and the fault bits
                cleared = until(lambda: not emu.latched, 0.5) and emu.fault_bits == 0
                host.send(enable=True)  # the high half: torque again
                back = until(lambda: emu.enabled and emu.applied_tau == TAU, 0.5)
                if len(emu.watchdog_trips) == n:
                    assert refused and cleared and back
                    return
            finally:
                host.close()
        pytest.fail("every attempt saw a watchdog trip the test did not cause (the test paused > 20 ms)")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        emu.close()
