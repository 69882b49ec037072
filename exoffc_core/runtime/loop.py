"""``ControlLoop``: the one stateful, threaded object. It owns the plant, the controller and the per-tick state.

Each tick, in order: apply queued commands whole (tick boundary) → read the sensors → q̇ (the
device's, or estimated) → control law → safety supervisor (``safety.supervisor``, the one step
no setting bypasses) → actuators → publish telemetry (ring), metrics and recording. It runs on a
background thread with deadline scheduling on a monotonic clock (``start``/``stop`` or a
``with`` block), or synchronously as fast as possible (``run_for``) with any clock. On stop, on
an exception inside the loop and at interpreter exit the last torque sent is zero. The loop asks
the plant's ``capabilities``, never which plant it has.
"""

from __future__ import annotations

import atexit
import logging
import math
import os
import queue
import threading
import weakref
from pathlib import Path

import numpy as np

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import check_sampled
from exoffc_core.control.law import ControlOutput
from exoffc_core.control.velocity import VelocityEstimator
from exoffc_core.errors import ExoffcError, InvalidParameter
from exoffc_core.plant import Plant, PlantState
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import Clock, FakeClock, MonotonicClock  # noqa: F401  (FakeClock re-exported for callers)
from exoffc_core.runtime.loop_commands import arm_block, describe, execute
from exoffc_core.runtime.metrics import CycleMetrics, CycleTracker
from exoffc_core.runtime.pending import LoopTiming, PendingCommand
from exoffc_core.runtime.recording import Recorder
from exoffc_core.runtime.status import LoopStatus, PathStatus
from exoffc_core.runtime.telemetry import (
    FLAG_FAULT,
    OFFSETS,
    ROW_WIDTH,
    Telemetry,
    TelemetryRing,
)
from exoffc_core.runtime.tick_row import pack_row, tick_flags, unwrap
from exoffc_core.safety.supervise import ARM_RAMP_S, SafetyLimits, Verdict, fault_names
from exoffc_core.safety.supervisor import LoopSupervisor
from exoffc_core.sim.simulated_leg import patient_plant

log = logging.getLogger(__name__)
STATUS_EVERY = 200
"""Ticks between refreshes of the device part of ``status`` (link meters, why Arm would be refused)."""
_LIVE_LOOPS: weakref.WeakSet[ControlLoop] = weakref.WeakSet()


@atexit.register
def _stop_all_loops() -> None:
    for loop in list(_LIVE_LOOPS):
        loop.stop()


class ControlLoop:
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
        self.velocity = VelocityEstimator(self.period, velocity_cutoff_hz)
        self.ring = TelemetryRing(max(1, int(round(history_seconds * rate_hz))))
        self.cycles = CycleTracker(controller.path.length)
        self.recorder = recorder
        self.timing = LoopTiming()
        self.tick_count = 0
        self.paused = False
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
        """Torque reaches the plant only while armed; any fault disarms, and only ``Arm`` re-arms."""
        self._q_bad = False
        self._seen_valid = plant.last_valid_time
        self._valid_tick_time = 0.0  # a link is connected once its first state came
        self.dead = False
        """True once an exception ended the loop: it will not tick again."""
        self._logged_fault: str | None = None
        self._closed = False
        self._queue: queue.SimpleQueue[PendingCommand] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._s_unwrapped: float | None = None
        self._s_prev = 0.0
        self._last_wall: float | None = None
        self._speed_ref: tuple[float, float] | None = None
        self._row = np.zeros(ROW_WIDTH)
        self._verdict: Verdict | None = None
        self._device_view: dict = {"link": None, "arm_block": ""}
        self.true_theta = plant.true_parameters()
        """The plant's true parameters a (what the known-model mode applies), None on hardware."""
        self._refresh_device_view()
        _LIVE_LOOPS.add(self)

    # -- the client side ----------------------------------------------------------------------
    def submit(self, command: C.Command) -> PendingCommand:
        """Queue a command; it is applied whole at the start of the next tick.

        Work too slow for a tick (building a patient's desired gait, opening recording files) is
        done here, in the submitting thread; the tick only swaps the prepared object in.
        """
        if not isinstance(command, C.Command):
            pending = PendingCommand(command)
            pending.resolve(C.CommandResult(False, f"not a command: {type(command).__name__}"))
            return pending
        pending = PendingCommand(command)
        try:
            patient = command.patient if isinstance(command, (C.SetPatient, C.LoadSettings)) else None
            if patient is not None and self.plant.capabilities.simulated_patient:
                pending.prepared = patient_plant(self.plant).prepare_patient(patient)
            elif isinstance(command, C.StartRecording):
                pending.prepared = Recorder(Path(command.directory), command.name, self.settings()).start()
        except Exception as exc:
            pending.prepared = f"{type(exc).__name__}: {exc}"
            if isinstance(command, (C.SetPatient, C.LoadSettings)):
                pending.resolve(C.CommandResult(False, str(exc)))
                return pending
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
        ctrl = self.controller
        return LoopStatus(
            fault=self.fault,
            stop_latched=self.stop_latched,
            armed=self.armed,
            paused=self.paused,
            dead=self.dead,
            mode=ctrl.mode,
            frozen=ctrl.frozen,
            gains=ctrl.gains,
            assistance=ctrl.assistance_target,
            compensation=ctrl.compensation_target,
            speed_factor=self.speed_factor,
            recording=self.recorder is not None and self.recorder.running,
            source=self.plant.capabilities.source,
            patient=self.plant.describe_patient(),
            cycles_completed=len(self.cycles.completed),
            link=self._device_view["link"],
            safety=self.supervisor.status(self._device_view["arm_block"]),
            fault_log=tuple(self.supervisor.log.recent()),
            path=PathStatus(l1_m=ctrl.path.l1, l2_m=ctrl.path.l2, length_m=ctrl.path.length, source=ctrl.path.source),
        )

    def query(self, name: str, *args) -> object:
        """Read-only questions a client may ask across a process boundary: "status", "cycles" (since index)."""
        if name == "status":
            return self.status()
        if name == "cycles":
            start = int(args[0]) if args else 0
            return list(self.cycles.completed[start:])
        raise InvalidParameter(f"unknown query {name!r}")

    # -- lifecycle ----------------------------------------------------------------------------
    def start(self) -> None:
        """Run on a background thread until ``stop``."""
        if self.dead or self._closed:
            raise RuntimeError("this loop ended (exception or close); build a new one")
        if self._thread is not None:
            raise RuntimeError("the loop is already running")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="exoffc-control-loop", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread (if any) and command zero torque. Idempotent."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)
            if thread.is_alive():
                log.error("the control loop thread did not stop within 5 s")
                return  # it still owns the plant; it sends zero torque itself when it ends
        self._thread = None
        self._zero_torque()
        if self.recorder is not None:
            self.log_event("loop_stopped", "loop", "")
            rec, self.recorder = self.recorder, None
            rec.stop()

    def close(self) -> None:
        """Stop, then close the plant (frees its resources: a socket, for hardware). Idempotent."""
        self.stop()
        if not self._closed:
            self._closed = True
            self.plant.close()
        _LIVE_LOOPS.discard(self)

    def __enter__(self) -> ControlLoop:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def run_for(self, duration: float) -> None:
        """Run ticks synchronously, as fast as the clock allows, for ``duration`` [s] of loop time.

        An exception inside a tick latches a fault, sends zero torque and is raised again.
        """
        try:
            for _ in range(round(duration * self.rate_hz)):
                self.step()
        except Exception as exc:
            self._die(exc)
            raise

    def _run(self) -> None:
        if self.realtime_priority is not None:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.realtime_priority))
                self.timing.realtime = True
            except (AttributeError, PermissionError, OSError) as exc:
                log.info("real-time priority refused (%s); the loop runs at normal priority", exc)
        deadline = self.clock.now()
        try:
            while not self._stop.is_set():
                self.step()
                deadline += self.period / self.speed_factor
                now = self.clock.now()
                if now > deadline + self.period / self.speed_factor:
                    self.timing.overruns += 1
                    deadline = now
                self.clock.sleep_until(deadline)
        except Exception as exc:
            log.exception("control loop stopped by an exception; torque set to zero")
            self._die(exc)
        finally:
            self._zero_torque()

    def _die(self, exc: BaseException) -> None:
        """After an exception in a tick: latch the fault, zero torque, and say so in the telemetry and the log."""
        self.fault = f"exception in the control loop: {type(exc).__name__}: {exc}"
        self.dead = True
        self._zero_torque()
        try:
            row = self._row.copy()
            row[OFFSETS["tau"]] = 0.0
            row[OFFSETS["tau_cmd"]] = 0.0
            row[OFFSETS["flags"]] = int(row[OFFSETS["flags"]][0]) | FLAG_FAULT
            self.ring.write(row)
            self.log_event("fault", "loop", self.fault)
        except Exception:
            log.exception("could not publish the fault")
        if self.recorder is not None:
            rec, self.recorder = self.recorder, None
            threading.Thread(target=rec.stop, name="exoffc-recording-stop").start()

    def _zero_torque(self) -> None:
        try:
            self.plant.enable = False  # the device disables, too
            self.plant.apply(np.zeros(2))
        except Exception:
            log.exception("could not command zero torque")

    # -- one tick -----------------------------------------------------------------------------
    def step(self) -> None:
        """One tick: commands, sensors, controller, limits, actuators, telemetry."""
        wall0 = self.clock.now()
        if self.tick_count == 0:
            self.plant.heartbeat()  # a fresh state for the first tick, however long ago the link opened
        while True:
            try:
                pending = self._queue.get_nowait()
            except queue.Empty:
                break
            pending.resolve(self._apply(pending))
        if self.fault != self._logged_fault:
            self.log_event("fault" if self.fault else "fault_cleared", "loop", self.fault or "")
            self._logged_fault = self.fault
        state = self.plant.read()
        q = state.q
        finite = bool(np.all(np.isfinite(q)))
        device_qd = state.qd
        if device_qd is not None:
            # A device measures q̇ on its own clock; differencing the host's irregular samples of a
            # free-running device would not (a tick that saw no new frame would read as a jolt).
            qd = np.asarray(device_qd, dtype=float)
        elif finite:
            if self._q_bad:  # a sensor came back: do not differentiate across the gap
                self.velocity.reset(q)
            qd = self.velocity.update(q)
        else:
            qd = np.full(2, np.nan)
        self._q_bad = not finite
        ctrl, sup, plant = self.controller, self.supervisor, self.plant
        t_safe = self.safety_time()
        valid_t = self._last_valid_state_time(t_safe)
        # One reading of the fault per tick: another thread (the process relay) may latch it meanwhile.
        external = self.fault is not None and int(sup.state.latched) == 0
        if external:
            sup.disarm()
        armed = sup.armed
        # Device stop and fault bits latch while armed; disarmed they block Arm (``arm_block``), so a
        # device that clears its latch on the host's enable-low frame is not re-latched by the reply.
        device_stop = armed and state.device_stop
        device_fault = armed and state.device_fault
        verdict: Verdict | None = None
        out = None
        if armed and not self.paused and finite and bool(np.all(np.isfinite(qd))):

            def gate(tau_cmd: np.ndarray) -> tuple[np.ndarray, bool]:
                nonlocal verdict
                verdict = sup.check(q, qd, tau_cmd, t_safe, valid_t, device_stop, device_fault)
                return verdict.tau, bool(verdict.adapt_allowed)

            ctrl.step(q, qd, self.period, gate=gate)
            out = ctrl.last
        if verdict is None:
            verdict = sup.check(q, qd, np.zeros(2), t_safe, valid_t, device_stop, device_fault)
            out = None
        tau = np.array(verdict.tau)
        if int(verdict.latched) and self.fault is None:
            self.fault = sup.cause or f"safety fault: {fault_names(int(verdict.latched))}"
        faulted = self.fault is not None
        plant.enable = sup.armed
        plant.stop = self.stop_latched
        # Paused, the simulated leg stands still (its time stops, armed or not: an operator can
        # hold it, reset its pose and arm); hardware gets the supervisor's torque every tick.
        if not (self.paused and plant.capabilities.simulated_patient):
            plant.apply(tau)
        self._verdict = verdict
        self._publish(state, qd, tau, out, wall0, faulted)
        self.tick_count += 1
        if self.tick_count % STATUS_EVERY == 1 or self._view_key != (self.armed, self.fault):
            self._refresh_device_view()

    def _refresh_device_view(self) -> None:
        """What ``status`` reports of the device and of Arm, computed here on the loop's thread:
        the link's meters and socket belong to this thread, and ``status`` is asked from others."""
        self._view_key = (self.armed, self.fault)
        self._device_view = {
            "link": self.plant.link_status(),
            "arm_block": "" if self.armed else self.arm_block(),
        }

    def _publish(self, state: PlantState, qd: np.ndarray, tau: np.ndarray, out: ControlOutput | None,
                 wall0: float, faulted: bool) -> None:  # fmt: skip
        ctrl = self.controller
        if out is not None:
            s = out.projection.s
            self._s_unwrapped = (
                s if self._s_unwrapped is None else unwrap(self._s_unwrapped, self._s_prev, s, ctrl.path.length)
            )
            self._s_prev = s
        v = self._verdict
        flags = tick_flags(
            paused=self.paused, frozen=ctrl.frozen, saturated=v is not None and bool(v.saturated), faulted=faulted,
            pushing=self.plant.pushing, stop=self.stop_latched, armed=self.supervisor.armed, ramping=ctrl.ramping,
        )  # fmt: skip
        wall1 = self.clock.now()
        period = math.nan if self._last_wall is None else wall0 - self._last_wall
        self._last_wall = wall0
        if self._speed_ref is None or wall0 - self._speed_ref[0] >= 1.0:
            if self._speed_ref is not None:
                self.timing.achieved_speed = (state.t - self._speed_ref[1]) / (wall0 - self._speed_ref[0])
            self._speed_ref = (wall0, state.t)
        row = self._row
        pack_row(
            row, tick=self.tick_count, state=state, qd=qd, tau=tau, out=out, s_unwrapped=self._s_unwrapped,
            controller=ctrl, true_theta=self.true_theta, arm_scale=self.arm_scale,
            faults=0 if v is None else int(v.faults), latched=int(self.supervisor.state.latched), flags=flags,
            period=period, period_error=period - self.period / self.speed_factor, overruns=self.timing.overruns,
            compute=wall1 - wall0, achieved_speed=self.timing.achieved_speed,
        )  # fmt: skip
        self.ring.write(row)
        if out is not None:
            self.cycles.update(row, self.period)
        if self.recorder is not None:
            self.recorder.record(row)

    def settings(self) -> dict:
        """What a recording's sidecar keeps of this session's settings (JSON-friendly)."""
        ctrl = self.controller
        out = {
            "rate_hz": self.rate_hz,
            "gains": ctrl.gains.model_dump(mode="json"),
            "mode": ctrl.mode,
            "assistance": ctrl.assistance,
            "exact_frame": ctrl.exact_frame,
            "safety_limits": self.supervisor.limits.model_dump(mode="json"),
            "velocity_cutoff_hz": self.velocity.cutoff_hz,
            "path": {
                "source": ctrl.path.source,
                "l1_m": ctrl.path.l1,
                "l2_m": ctrl.path.l2,
                "length_m": ctrl.path.length,
            },
            "plant": self.plant.capabilities.source,
        }
        patient = self.plant.describe_patient()
        if patient is not None:
            out["patient"] = patient
        return out

    @property
    def arm_scale(self) -> float:
        """The arming ramp on the torque in the last tick, in [0, 1] (0 while disarmed or faulted)."""
        return self.supervisor.ramp

    @property
    def armed(self) -> bool:
        """Armed and nothing latched: torque may reach the plant."""
        return self.supervisor.armed

    @property
    def _ticks_are_time(self) -> bool:
        # The simulated leg and a lockstep device advance one period per tick, whatever the wall clock.
        return self.plant.capabilities.ticks_are_time

    def safety_time(self) -> float:
        """The supervisor's clock [s]: loop time (ticks × T) where the plant advances one period per
        tick (the simulated leg, a lockstep device), so a stalled host is not a lost device; the
        monotonic clock for a free-running device (the link stamps its frames with it)."""
        return self.loop_time if self._ticks_are_time else self.clock.now()

    def _last_valid_state_time(self, now: float) -> float:
        """When the last valid state came, on the supervisor's clock (NaN: none yet)."""
        plant = self.plant
        if not plant.capabilities.device:
            return now  # no link to go stale: every reading is fresh
        last = plant.last_valid_time
        if not self._ticks_are_time:
            return math.nan if last is None else last
        if last != self._seen_valid:  # a lockstep reply arrived since the last tick: fresh now
            self._seen_valid, self._valid_tick_time = last, now
        return self._valid_tick_time

    @property
    def loop_time(self) -> float:
        """Loop clock [s]: ticks × period (monotonic; the plant's own time restarts on ResetPose)."""
        return self.tick_count * self.period

    def arm_block(self) -> str:
        """Why ``Arm`` would be refused now ("" when it would be taken): ``loop_commands.arm_block``."""
        return arm_block(self)

    def stale(self) -> bool:
        """No valid state within the watchdog time, on the supervisor's clock."""
        now = self.safety_time()
        return not (now - self._last_valid_state_time(now) <= self.supervisor.limits.watchdog_timeout(self.period))

    def log_event(self, kind: str, sender: str, detail: dict | str) -> None:
        """Add an event to the recording's log (if one runs), at loop time."""
        if self.recorder is not None:
            self.recorder.event(self.loop_time, kind, sender, detail)

    # -- commands -----------------------------------------------------------------------------
    def restart_phase_unwrap(self) -> None:
        """The next tick's σ starts the unwrapped arc length afresh (after a pose reset)."""
        self._s_unwrapped = None

    def _apply(self, pending: PendingCommand) -> C.CommandResult:
        cmd = pending.command
        ok, reason = (True, "") if self.plant.capabilities.simulated_patient else C.applies_to_hardware(cmd)
        if ok:
            try:
                self._execute(cmd, pending.prepared)
            except (ExoffcError, ValueError) as exc:
                ok, reason = False, str(exc)
            except Exception as exc:  # a malformed command must not end the loop: refuse it, say why
                log.exception("command %s failed", type(cmd).__name__)
                ok, reason = False, f"{type(cmd).__name__} failed: {type(exc).__name__}: {exc}"
        try:
            self.log_event(type(cmd).__name__, cmd.sender, {"accepted": ok, "reason": reason, "command": describe(cmd)})
        except Exception:
            log.exception("could not log a command")
        return C.CommandResult(ok, reason, self.tick_count if ok else -1)

    def _execute(self, cmd: C.Command, prepared: object = None) -> None:
        execute(self, cmd, prepared)
