"""Test stand-ins shared by the loop tests: a hardware plant (``DevicePlant``) without a device."""

from __future__ import annotations

import dataclasses

import numpy as np

from exoffc_core.plant import PlantState
from exoffc_core.runtime.clock import FakeClock


@dataclasses.dataclass(frozen=True, slots=True)
class DeviceState(PlantState):
    """A state with the device's stop and fault bits, as ``hardware_link.LinkState`` has them."""

    device_stop: bool = False
    device_fault: bool = False


class HardwareStandIn:
    """A non-simulated plant (what a hardware link looks like to the loop, ``DevicePlant``), recording what it is sent.

    Every state it gives is valid at the loop clock's time (set ``clock``; ``silent`` stops that).
    """

    is_simulated = False

    def __init__(self, period: float = 0.001, clock: FakeClock | None = None) -> None:
        self.period = period
        self.clock = clock or FakeClock()
        self.t = 0.0
        self.sent: list[np.ndarray] = []
        self.enables: list[bool] = []
        self.fail_at: int | None = None
        self.enable = False
        self.stop = False
        self.calibrated = True
        self.silent = False
        self.last_valid_time: float | None = self.clock.now()  # as the link: connected means one state came
        self.device_limits = (np.radians([90.0, 0.0]), np.radians([270.0, 120.0]), np.array([100.0, 100.0]))
        self.rebaselined = 0
        self.q = np.radians([170.0, 25.0])
        """The angles the next state reports [rad] (a test may set NaN)."""
        self.device_stop = False
        self.device_fault = False
        self.state = DeviceState(0.0, np.array(self.q), np.zeros(2))

    def reset(self, q):
        raise RuntimeError("hardware cannot be reset")

    def read(self) -> PlantState:
        if self.fail_at is not None and len(self.sent) >= self.fail_at:
            raise OSError("sensor bus error (injected)")
        if not self.silent:
            self.last_valid_time = self.clock.now()
            self.state = DeviceState(self.t, np.array(self.q, dtype=float), np.zeros(2),
                                     device_stop=self.device_stop, device_fault=self.device_fault)  # fmt: skip
        return self.state

    def apply(self, tau):
        self.sent.append(np.array(tau, dtype=float))
        self.enables.append(self.enable)
        self.t += self.period
        self.clock.sleep_until(self.clock.now() + self.period)  # a device exchange takes a period

    def close(self):
        pass

    def stale(self, now=None):
        return self.last_valid_time is None or (self.clock.now() if now is None else now) - self.last_valid_time > 0.01

    def rebaseline(self):
        self.rebaselined += 1

    def check_limits(self, q_min, q_max, torque_limit):
        lo, hi, tl = self.device_limits
        ok = (
            np.all(np.asarray(q_min) >= lo)
            and np.all(np.asarray(q_max) <= hi)
            and np.all(np.asarray(torque_limit) <= tl)
        )
        return "" if ok else "outside the stand-in's limits"

    def link_status(self):
        return {"address": "stand-in", "fault_bits": []}
