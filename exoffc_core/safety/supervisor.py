"""``LoopSupervisor``: the safety supervisor of one running leg, the state around the pure ``safety.supervise``.

The control loop holds one and calls ``check`` exactly once per tick, between the controller
and the actuators, whatever the loop is doing (running, paused, disarmed, faulted): the
watchdog, non-finite readings and the device's stop and fault bits are watched all the time.
Operators' acts (STOP, arm, disarm, reset, new limits) change the state here, at a tick
boundary; ``safety.supervise`` decides what each tick may send. Every fault it raises goes
to the non-blocking ``FaultLog``; the first latching one since the last reset is the ``cause``
the dashboard shows.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict

from exoffc_core.safety.fault_log import FaultLog
from exoffc_core.safety.supervise import (
    ARM_RAMP_S,
    LATCHING,
    Fault,
    FaultEvent,
    LimitsChange,
    SafetyLimits,
    SupervisorState,
    Transition,
    Verdict,
    arm,
    disarm,
    fault_names,
    lost_after_time,
    reset,
    set_limits,
    supervise,
)
from exoffc_core.safety.supervise_kernel import (
    ARM_TIME,
    ARMED,
    LAST_FAULTS,
    LAST_TAU0,
    LAST_TAU1,
    LATCHED,
    LEG_STATE,
    RAMP,
)


class SafetyStatus(BaseModel):
    """The supervisor's side of the loop's status (``runtime.status.LoopStatus.safety``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    latched: str
    """Names of the latched faults, "|"-joined ("NONE" when nothing latched)."""
    faults_now: str
    """Names of the faults of the last tick ("NONE" when none)."""
    cause: str | None
    """What latched the first fault, in words (None: nothing latched)."""
    arm_ramp_s: float
    """[s] how long the torque takes to ramp in after Arm."""
    limits: SafetyLimits
    """The limits in force."""
    watchdog_s: float
    """[s] the longest gap between valid states before the torque is zeroed (STALE, nothing latched)."""
    lost_after_s: float
    """[s] the longest gap before WATCHDOG latches: max(``watchdog_s``, the device's declared ``state_gap``)."""
    events_recorded: int
    event_counts: dict[str, int]
    log_write_errors: int
    """Writes of the fault log that failed (counted, never blocking the loop)."""
    arm_block: str
    """Why Arm would be refused now ("" when it would be taken)."""


class LoopSupervisor:
    """The supervisor state of one leg between ticks.

    Args:
        limits: Safety limits in force at the start.
        period: Loop period T [s].
        armed_at: Start armed, as if armed at this time [s] (None: start disarmed). The
            simulated leg starts armed with the ramp already done; hardware starts disarmed.
    """

    def __init__(self, limits: SafetyLimits, period: float, armed_at: float | None = None) -> None:
        self.limits = limits
        self.period = period
        self.values = np.zeros(LEG_STATE)
        """The state between ticks as floats (``supervise_kernel.LEG_STATE``): what the loop's compiled tick
        updates in place; ``state`` reads and writes it as a ``SupervisorState``."""
        self.state = (
            SupervisorState.initial()
            if armed_at is None
            else SupervisorState(armed=True, arm_time=armed_at, last_tau=np.zeros(2))
        )
        self.link_tolerance = 0.0
        """[s] how late the device declares its states may come (its CONFIG's ``state_gap``; 0 for a plant with no
        link): a state older than the watchdog time is STALE (zero torque), and only older than ``lost_after()``
        does WATCHDOG latch."""
        self.log = FaultLog()
        self.cause: str | None = None
        """The first latching fault since the last reset, as text (None: none)."""
        self.cause_event: FaultEvent | None = None
        """That fault's event (None: none)."""
        self._stop_request = False
        # The compiled core (supervise_kernel) compiles, or loads from numba's cache, on its first call: here,
        # before any tick. A disarmed leg at rest; the verdict is discarded.
        zero = np.zeros(2)
        supervise(zero, zero, zero, 0.0, 0.0, SupervisorState.initial(), limits, period)

    # -- each tick --------------------------------------------------------------------------------
    def check(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        tau_cmd: np.ndarray,
        t: float,
        last_valid_state_t: float,
        device_stop: bool = False,
        device_fault: bool = False,
    ) -> Verdict:
        """This tick's verdict (``safety.supervise``): the torque to send, the faults, the new state."""
        v = supervise(
            q, qd, tau_cmd, t, last_valid_state_t, self.state, self.limits, self.period,
            stop_requested=self._stop_request, device_stop=device_stop, device_fault=device_fault,
            lost_after=self.lost_after(),
        )  # fmt: skip
        return self.take(v)

    def lost_after(self) -> float:
        """[s] the age of the last valid state at which WATCHDOG latches: max(watchdog time, ``link_tolerance``)."""
        return lost_after_time(self.limits.watchdog_timeout(self.period), self.link_tolerance)

    @property
    def state(self) -> SupervisorState:
        """The state between ticks (built from ``values`` on each read)."""
        v = self.values
        return SupervisorState(armed=bool(v[ARMED]), arm_time=float(v[ARM_TIME]), latched=Fault(int(v[LATCHED])),
                               last_tau=v[LAST_TAU0:LAST_TAU1 + 1].copy(),
                               last_faults=Fault(int(v[LAST_FAULTS])))  # fmt: skip

    @state.setter
    def state(self, s: SupervisorState) -> None:
        v = self.values
        v[ARMED], v[ARM_TIME], v[LATCHED] = float(bool(s.armed)), float(s.arm_time), int(s.latched)
        v[LAST_FAULTS], v[LAST_TAU0], v[LAST_TAU1] = int(s.last_faults), s.last_tau[0], s.last_tau[1]

    @property
    def stop_requested(self) -> bool:
        """A STOP waits for this tick's verdict."""
        return self._stop_request

    def take(self, v: Verdict) -> Verdict:
        """Keep this tick's verdict (``check``'s, or one the supervised law step reached with the same compiled
        core): the new state, the fault log, the cause; a STOP request is then spent."""
        self.state = v.state
        self.values[RAMP] = float(v.ramp)
        self.record(v.events)
        return v

    def record(self, events: tuple[FaultEvent, ...]) -> None:
        """The tick's fault events to the log (the first latching one since the reset is the ``cause``); a STOP
        request is then spent (the tick that saw it has latched it)."""
        self._stop_request = False
        if events:
            self.log.record(events)
            if self.cause is None:
                first = next((e for e in events if e.cause in LATCHING), None)
                if first is not None:
                    self.cause, self.cause_event = str(first), first

    # -- operators' acts (at a tick boundary) ------------------------------------------------------
    def request_stop(self) -> None:
        """STOP: the next ``check`` latches it (zero torque in that very tick)."""
        self._stop_request = True

    def arm(self, t: float) -> Transition:
        tr = arm(self.state, t)
        if tr.accepted:
            self.state = tr.state
        return tr

    def disarm(self) -> None:
        self.state = disarm(self.state)

    def reset(self) -> None:
        """Clear every latched fault; stays disarmed."""
        self.state = reset(self.state)
        self.cause = self.cause_event = None

    def set_limits(self, new: SafetyLimits) -> LimitsChange:
        change = set_limits(self.state, self.limits, new)
        self.limits = change.limits
        return change

    # -- reading -------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        """Armed and nothing latched: torque may reach the actuators."""
        v = self.values
        return bool(v[ARMED] != 0.0 and v[LATCHED] == 0.0)

    @property
    def latched(self) -> Fault:
        return Fault(int(self.values[LATCHED]))

    @property
    def ramp(self) -> float:
        """The arming ramp factor of the last tick, in [0, 1] (0 when no torque was allowed)."""
        return float(self.values[RAMP])

    def status(self, arm_block: str = "") -> SafetyStatus:
        """Latched and current faults, the limits in force, the log's counts; ``arm_block`` is the loop's."""
        faults_now = int(self.values[LAST_FAULTS])
        return SafetyStatus(
            latched=fault_names(int(self.state.latched)),
            faults_now=fault_names(faults_now),
            cause=self.cause,
            arm_ramp_s=ARM_RAMP_S,
            limits=self.limits,
            watchdog_s=self.limits.watchdog_timeout(self.period),
            lost_after_s=self.lost_after(),
            events_recorded=self.log.recorded,
            event_counts=dict(self.log.counts),
            log_write_errors=self.log.write_errors,
            arm_block=arm_block,
        )
