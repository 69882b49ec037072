"""``ControlLoop``: the one stateful, threaded object. It owns the plant, the controller and the per-tick state.

Each tick, in order: apply queued commands whole (tick boundary) → read the sensors → q̇ (the
device's, or estimated) → control law → safety supervisor (``safety.supervisor``, the one step
no setting bypasses) → actuators → publish telemetry (ring), metrics and recording. From the
sensors to the telemetry row a tick is one compiled call (``tick_kernel.loop_tick``, through
``tick_call.TickCall``), the simulated leg's read and period included. It runs on a
background thread with deadline scheduling on a monotonic clock (``start``/``stop`` or a
``with`` block), or synchronously as fast as possible (``run_for``) with any clock. On stop, on
an exception inside the loop and at interpreter exit the last torque sent is zero. The loop asks
the plant's ``capabilities``, never which plant it has.
"""

from __future__ import annotations

import logging
import queue

import numpy as np

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import check_sampled
from exoffc_core.control.law import start_phase
from exoffc_core.control.progression import Progression, ProgressionSettings
from exoffc_core.errors import InvalidParameter
from exoffc_core.gaps import GapRecord
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.plant import Plant
from exoffc_core.realtime import check_fifo_priority
from exoffc_core.runtime import catch_loop, progression_loop
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.catch_cycles import CatchCycles, CatchSettings
from exoffc_core.runtime.clock import Clock, FakeClock, MonotonicClock  # noqa: F401  (FakeClock re-exported for callers)
from exoffc_core.runtime.event_journal import EventJournal, event_record
from exoffc_core.runtime.joint_velocity import JointVelocity
from exoffc_core.runtime.link_fault_text import link_fault_text
from exoffc_core.runtime.loop_commands import apply, arm_block, prepare
from exoffc_core.runtime.loop_lifecycle import LoopLifecycle
from exoffc_core.runtime.loop_report import loop_settings, loop_status
from exoffc_core.runtime.metrics import CycleMetrics, CycleTracker
from exoffc_core.runtime.pending import PendingCommand
from exoffc_core.runtime.state_freshness import StateFreshness
from exoffc_core.runtime.status import LoopStatus
from exoffc_core.runtime.telemetry import OFFSETS, ROW_WIDTH, Telemetry, TelemetryRing
from exoffc_core.runtime.tick_call import TickCall
from exoffc_core.runtime.tick_kernel import COMPUTE
from exoffc_core.runtime.tick_row import ArcLengthUnwrap
from exoffc_core.runtime.timing import LoopTiming
from exoffc_core.safety.supervise import ARM_RAMP_S, Fault, FaultEvent, SafetyLimits, fault_names
from exoffc_core.safety.supervise_kernel import LAST_TAU0, LAST_TAU1, LATCHED
from exoffc_core.safety.supervised_law import step_events
from exoffc_core.safety.supervisor import LoopSupervisor

log = logging.getLogger(__name__)
D_COLUMN = OFFSETS["d"].start
"""The telemetry column of d (what catch cycles watch)."""
STATUS_EVERY = 200
"""Ticks between refreshes of the device part of ``status`` (link meters, why Arm would be refused)."""


class ControlLoop(LoopLifecycle):
    """Controller + plant at a fixed rate, commands in, telemetry out.

    Args:
        plant: The leg (``SimulatedLeg`` or a hardware link).
        controller: The controller (its path and gains); the loop owns it from now on.
        rate_hz: Control rate [Hz] (default 1 kHz); the plant's period must match.
        clock: Clock for scheduling (default: monotonic wall clock).
        speed_factor: Multiple of real time for a simulated plant, 0.1–10.
        history_seconds: Length of the telemetry ring [s].
        torque_limit: Per-joint torque limit [N·m] when ``safety_limits`` is not given.
        safety_limits: The supervisor's limits (torque, torque rate, range of motion, velocity).
        velocity_cutoff_hz: Cutoff of the q̇ estimator [Hz].
        recorder: Optional ``recording.Recorder`` fed each tick.
        ramp_seconds: Gains and assistance levels reach newly set values over at least this [s].
        realtime_priority: If given, the loop thread asks for SCHED_FIFO at this priority (1–99;
            Linux, needs the right to: root or CAP_SYS_NICE); refused, it runs on at normal priority.
    """

    def __init__(
        self,
        plant: Plant,
        controller: AdaptiveFFC,
        rate_hz: float = 1000.0,
        clock: Clock | None = None,
        speed_factor: float = 1.0,
        history_seconds: float = 60.0,
        torque_limit: float = 100.0,
        velocity_cutoff_hz: float = 200.0,
        recorder=None,
        realtime_priority: int | None = None,
        ramp_seconds: float = 1.0,
        safety_limits: SafetyLimits | None = None,
    ) -> None:
        self.period = 1.0 / rate_hz
        try:  # refused here, at once, rather than inside the loop's thread
            if realtime_priority is not None:
                check_fifo_priority(realtime_priority)
        except ValueError as exc:
            raise InvalidParameter(f"realtime_priority: {exc}") from None
        self.realtime_priority = realtime_priority
        if abs(plant.period - self.period) > 1e-12:
            raise InvalidParameter(f"plant period {plant.period} s does not match the loop rate {rate_hz} Hz")
        check_sampled(controller.gains, rate_hz)
        controller.torque_limit = None  # the supervisor limits the torque
        self.plant, self.controller = plant, controller
        self.rate_hz = rate_hz
        self.clock: Clock = clock or MonotonicClock()
        caps = plant.capabilities
        if not (0.1 <= speed_factor <= 10.0) or (speed_factor != 1.0 and not caps.simulated_patient):
            raise InvalidParameter(f"speed_factor must be in [0.1, 10] (1 on hardware), got {speed_factor!r}")
        self.speed_factor = speed_factor
        self.velocity = JointVelocity(self.period, velocity_cutoff_hz)
        self.ring = TelemetryRing(max(1, int(round(history_seconds * rate_hz))))
        self.cycles = CycleTracker(controller.path.length)
        self.recorder = recorder
        self.path_choice: PathChoice | None = None
        """How the controller's path was made (``process.build_loop`` sets it; None: a path given as it is)."""
        self.journal = EventJournal()
        """Every event logged (``event_journal``): a recording outside this process reads it (query "events")."""
        self.progression: Progression | None = None
        """Progressive assistance, while on (``runtime.progression_loop``)."""
        self.progression_settings = ProgressionSettings()
        """The settings StartProgression uses unless it brings its own (a preset's, by LoadSettings)."""
        self.catch: CatchCycles | None = None
        """Catch cycles, while on (``runtime.catch_loop``)."""
        self.catch_settings = CatchSettings()
        """The settings StartCatchCycles uses unless it brings its own."""
        self.clinician_level = controller.assistance_target
        """The field level last set by hand: where a progression starts, and what a fault returns to."""
        self.timing = LoopTiming()
        self.tick_count, self.paused = 0, False
        self.fault: str | None = None
        """Why the loop holds zero torque (latched until ResetFault), or None."""
        self.stop_latched = False
        """True from a STOP until ResetFault."""
        if ramp_seconds < 0:
            raise InvalidParameter("ramp_seconds must be ≥ 0")
        self.ramp_seconds = ramp_seconds
        limits = safety_limits if safety_limits is not None else SafetyLimits(torque_limit=(torque_limit, torque_limit))
        # The simulated leg starts armed (ramp done); hardware starts disarmed: an operator arms it.
        self.supervisor = LoopSupervisor(limits, self.period, -ARM_RAMP_S if caps.simulated_patient else None)
        self.supervisor.link_tolerance = caps.state_gap
        if caps.device and not caps.ticks_are_time:
            # A free-running device holds the last torque while this host stalls: the stalls are logged (LOOP_STALL).
            # A lockstep device waits for each command (its time is ticks), so a slow tick there is its reply's.
            self.timing.stalls = GapRecord(limits.watchdog_timeout(self.period))
        """Torque reaches the plant only while armed; any fault disarms, and only ``Arm`` re-arms."""
        self.freshness = StateFreshness(plant, self.clock)
        self.dead = False
        """True once an exception ended the loop: it will not tick again."""
        self._logged_fault: str | None = None
        self._closed = False
        self._queue: queue.SimpleQueue[PendingCommand] = queue.SimpleQueue()
        self._thread = None
        self.arc_length = ArcLengthUnwrap()
        self.device_link: dict | None = None
        """The link's meters as of the last refresh (None without a device)."""
        self.arm_refusal = ""
        """Why Arm would be refused, as of the last refresh ("" while armed or when it would be taken)."""
        self.true_theta = plant.true_parameters()
        """The plant's true parameters a (what the known-model mode applies), None on hardware."""
        self._tick = TickCall(self)
        self._tick.compile()  # here, not in the first tick
        self._warm_first_law_tick()
        self._refresh_device_view()
        self.keep_alive_until_exit()

    # -- the client side ----------------------------------------------------------------------
    def submit(self, command: C.Command) -> PendingCommand:
        """Queue a command; it is applied whole at the start of the next tick.

        Work too slow for a tick (building a patient's desired gait, opening recording files) is
        done here, in the submitting thread; the tick only swaps the prepared object in.
        """
        pending = prepare(self, command)
        if not pending.done:
            self._queue.put(pending)
        return pending

    def latest(self) -> Telemetry | None:
        """The newest snapshot (never blocks the loop)."""
        return self.ring.latest()

    def history(self, seconds: float | None = None, stride: int = 1) -> np.ndarray:
        """Telemetry rows of the last ``seconds`` (whole ring if None; every ``stride``-th), oldest first."""
        return self.ring.history(None if seconds is None else int(round(seconds * self.rate_hz)), stride)

    @property
    def completed_cycles(self) -> list[CycleMetrics]:
        return self.cycles.completed

    def status(self) -> LoopStatus:
        """The loop's non-numeric state (what a dashboard shows beside the telemetry), one field per fact."""
        return loop_status(self)

    def query(self, name: str, *args) -> object:
        """Read-only questions a client may ask across a process boundary: "status", "cycles" (since index),
        "events" (a ``JournalPage`` of the journal since a number), "settings" (what a recording keeps)."""
        if name == "status":
            return self.status()
        if name == "events":
            return self.journal.since(int(args[0]) if args else 0)
        if name == "settings":
            return self.settings()
        if name == "cycles":
            start = int(args[0]) if args else 0
            return list(self.cycles.completed[start:])
        raise InvalidParameter(f"unknown query {name!r}")

    # -- one tick -----------------------------------------------------------------------------
    def step(self) -> None:
        """One tick: commands, sensors, controller, limits, actuators, telemetry (``tick_kernel.loop_tick``)."""
        wall0 = self.clock.now()
        if self.tick_count == 0:
            self.plant.heartbeat()  # a fresh state for the first tick, however long ago the link opened
        while not self._queue.empty():  # this thread is its only reader: what empty() saw is still there
            pending = self._queue.get_nowait()
            pending.resolve(apply(self, pending))
        if self.fault != self._logged_fault:
            self.log_event("fault" if self.fault else "fault_cleared", "loop", self.fault or "")
            self._logged_fault = self.fault
            if self.fault is not None:
                catch_loop.on_fault(self)
                progression_loop.on_fault(self)
        sup, plant, tick = self.supervisor, self.plant, self._tick
        if tick.simulated:
            if plant.closed:  # type: ignore[attr-defined]
                raise RuntimeError("the simulated leg is closed")
            state, t = None, plant.t  # type: ignore[attr-defined]
        else:
            state = plant.read()
            t = state.t
        t_safe = self.safety_time()
        # One reading of the fault per tick: another thread (the process relay) may latch it meanwhile.
        if self.fault is not None and sup.values[LATCHED] == 0.0:
            sup.disarm()
        period = self.timing.tick(wall0, t)
        stalls = self.timing.stalls
        stalled = () if stalls is None or not period > stalls.threshold else (
            FaultEvent(t_safe, Fault.LOOP_STALL, None, period, stalls.threshold, "wall time since the last tick [s]"),
        )  # fmt: skip
        ring = self.ring
        slot = ring.next_slot()
        law, risen, adapted = tick(state, not self.paused, t_safe, self.freshness.last_valid(t_safe), slot, period,
                                   period - self.period / self.speed_factor)  # fmt: skip
        if risen:
            sup.record(stalled + step_events(risen, t_safe, tick.event_in, sup, self.period, tick.joint, tick.target))
        else:
            sup.record(stalled)
        if law:
            self.controller.end_compiled_sample(tick.law_out, tick.Y, tick.a_dot, adapted=bool(adapted))
        if sup.values[LATCHED] != 0.0 and self.fault is None:
            self.fault = sup.cause or f"safety fault: {fault_names(int(sup.values[LATCHED]))}"
            if plant.capabilities.device:
                stall_summary = None if stalls is None else stalls.summary(wall0)
                if why := link_fault_text(sup.cause_event, plant.link_status(), stall_summary, period, bool(stalled)):
                    self.fault += f" — {why}"
        if not tick.simulated:
            plant.enable = sup.armed
            plant.stop = self.stop_latched
            # Paused, a simulated plant stands still (its time stops, armed or not: an operator can hold it,
            # reset its pose and arm); hardware gets the supervisor's torque every tick.
            if not (self.paused and plant.capabilities.simulated_patient):
                plant.apply(np.array(sup.values[LAST_TAU0 : LAST_TAU1 + 1]))
        buffer = ring.buffer
        buffer[slot, COMPUTE] = self.clock.now() - wall0
        ring.publish()
        if law:
            done = self.cycles.update(buffer[slot], self.period)
            if done is not None:
                if catch_loop.scores(self):  # the progression judges ordinary cycles only
                    progression_loop.after_cycle(self, done)
                catch_loop.after_cycle(self, done)  # after it: a catch ramps down from the progression's new level
            if self.catch is not None:
                catch_loop.during_tick(self, buffer.item(slot, D_COLUMN))
        if self.recorder is not None:
            self.recorder.record(buffer[slot])
        self.tick_count += 1
        if self.tick_count % STATUS_EVERY == 1 or self._view_key != (self.armed, self.fault):
            self._refresh_device_view()

    def _warm_first_law_tick(self) -> None:
        """Load now what the first tick that runs the law calls for the first time: the phase seed
        (``control.law.start_phase``: ``kinematics.jacobian``) and the cycle metrics (``metrics_kernel.accumulate``).
        Numba loads each from its cache on its first call, 13–175 ms on this project's machine: an Arm on
        hardware must not wait for that (the device's watchdog trips at 20 ms). Nothing is kept."""
        start_phase(self.controller.path, np.array([np.pi, 0.3]), None, np.zeros(2))
        row = np.zeros(ROW_WIDTH)
        CycleTracker(self.controller.path.length).update(row, self.period)

    def _refresh_device_view(self) -> None:
        """The device part of ``status``, on the loop's thread (the link's socket belongs to it)."""
        self._view_key = (self.armed, self.fault)
        self.device_link, self.arm_refusal = self.plant.link_status(), "" if self.armed else self.arm_block()

    def settings(self) -> dict:
        """What a recording's sidecar keeps of this session's settings (JSON-friendly)."""
        return loop_settings(self)

    @property
    def arm_scale(self) -> float:
        """The arming ramp on the torque in the last tick, in [0, 1] (0 while disarmed or faulted)."""
        return self.supervisor.ramp

    @property
    def armed(self) -> bool:
        """Armed and nothing latched: torque may reach the plant."""
        return self.supervisor.armed

    def safety_time(self) -> float:
        """The supervisor's clock [s] (``state_freshness.StateFreshness``): loop time where the plant
        advances one period per tick, the monotonic clock for a free-running device."""
        return self.freshness.safety_time(self.loop_time)

    @property
    def loop_time(self) -> float:
        """Loop clock [s]: ticks × period (monotonic; the plant's own time restarts on ResetPose)."""
        return self.tick_count * self.period

    def arm_block(self) -> str:
        """Why ``Arm`` would be refused now ("" when it would be taken): ``loop_commands.arm_block``."""
        return arm_block(self)

    def log_event(self, kind: str, sender: str, detail: dict | str) -> None:
        """Log an event at loop time: to the journal, and to the recording the loop feeds (if one runs)."""
        event = event_record(self.loop_time, kind, sender, detail)
        self.journal.append(event)
        if self.recorder is not None:
            self.recorder.logged(event)

    # -- commands -----------------------------------------------------------------------------
    def restart_phase_unwrap(self) -> None:
        """The next tick's σ starts the unwrapped arc length afresh (after a pose reset)."""
        self.arc_length.restart()
