"""Test stand-ins: a hardware plant (``capabilities.device``) without a device, and a loop status to edit."""

from __future__ import annotations

import numpy as np

from exoffc_core.control.gains import FieldGains
from exoffc_core.plant import PlantCapabilities, PlantState
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.status import LoopStatus, PathStatus
from exoffc_core.safety.supervise import SafetyLimits
from exoffc_core.safety.supervisor import SafetyStatus
from exoffc_core.sim.patient import PatientModel


class HardwareStandIn:
    """A hardware plant (what a free-running hardware link looks like to the loop), recording what it is sent.

    Every state it gives is valid at the loop clock's time (set ``clock``; ``silent`` stops that).
    """

    capabilities = PlantCapabilities(simulated_patient=False, ticks_are_time=False, device=True)
    pushing = False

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
        self.tau_measured = np.zeros(2)
        """The torque the next state reports [N·m] (a test may set NaN)."""
        self.device_stop = False
        self.device_fault = False
        self.state = PlantState(0.0, np.array(self.q), np.zeros(2))

    def reset(self, q):
        raise RuntimeError("hardware cannot be reset")

    def read(self) -> PlantState:
        if self.fail_at is not None and len(self.sent) >= self.fail_at:
            raise OSError("sensor bus error (injected)")
        if not self.silent:
            self.last_valid_time = self.clock.now()
            self.state = PlantState(self.t, np.array(self.q, dtype=float), np.array(self.tau_measured, dtype=float),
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

    def heartbeat(self):
        return True

    def true_parameters(self):
        return None

    def describe_patient(self):
        return None

    def link_status(self):
        return {"address": "stand-in", "fault_bits": []}


def fake_status(*, safety: dict | None = None, **changes) -> LoopStatus:
    """A ``LoopStatus`` of an armed simulated session with the default gains, with fields changed.

    ``safety`` changes fields of its ``SafetyStatus``; with ``source="hardware"`` there is no patient.
    """
    base = {
        "fault": None, "stop_latched": False, "armed": True, "paused": False, "dead": False, "mode": "adaptive",
        "frozen": False, "gains": FieldGains(), "assistance": 1.0, "compensation": 1.0, "speed_factor": 1.0,
        "recording": False, "source": "simulated", "patient": PatientModel(), "cycles_completed": 0, "link": None,
        "fault_log": (), "path": PathStatus(l1_m=0.494, l2_m=0.405, length_m=1.4232, source="stand-in"),
        "safety": SafetyStatus(
            latched="NONE", faults_now="NONE", cause=None, arm_ramp_s=0.5, limits=SafetyLimits(), watchdog_s=0.01,
            lost_after_s=0.01, events_recorded=0, event_counts={}, log_write_errors=0, arm_block="",
        ),
    }  # fmt: skip
    if changes.get("source") == "hardware":
        base["patient"] = None
    status = LoopStatus(**{**base, **changes})
    if safety:
        status = status.model_copy(update={"safety": status.safety.model_copy(update=safety)})
    return status


def edit(status: LoopStatus, *, safety: dict | None = None, **changes) -> LoopStatus:
    """``status`` with fields changed (``safety``: fields of its ``SafetyStatus``)."""
    if changes.get("source") == "hardware":
        changes.setdefault("patient", None)
    out = status.model_copy(update=changes)
    if safety:
        out = out.model_copy(update={"safety": out.safety.model_copy(update=safety)})
    return out
