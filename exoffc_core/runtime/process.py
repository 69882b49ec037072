"""One loop-client API, two transports: the loop in this process (a thread) or in a process of its own.

``LoopConfig`` says what to build (``build_loop``). ``InThreadClient`` drives a ``ControlLoop``
in this interpreter; ``ProcessClient`` starts it in a separate process (``multiprocessing``,
spawn) and talks to it through a command pipe and a shared-memory telemetry ring (the seqlock of
``telemetry.TelemetryRing``, so no reader ever sees a torn snapshot). Both offer
``submit(cmd) -> CommandResult``, ``latest()``, ``history(seconds)`` and ``close()``.

If the client process dies (a crash, ``kill -9``), the loop process sees the pipe close, latches
a fault and commands zero torque from the next tick; it keeps the simulated leg at zero torque
for ``orphan_grace`` seconds (so a supervisor can still read the telemetry) and then exits.
"""

from __future__ import annotations

import atexit
import dataclasses
import ipaddress
import multiprocessing as mp
import re
import signal
import threading
import time
from multiprocessing import shared_memory

import numpy as np

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import FieldGains
from exoffc_core.control.law import Mode
from exoffc_core.control.progression import ProgressionSettings
from exoffc_core.errors import ExoffcError, InvalidParameter
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.plant import Plant
from exoffc_core.realtime import LOOP_PRIORITY
from exoffc_core.runtime import commands as C
from exoffc_core.runtime import progression_loop
from exoffc_core.runtime.catch_cycles import CatchSettings
from exoffc_core.runtime.loop import ControlLoop
from exoffc_core.runtime.metrics import CycleMetrics, cycles_from_history
from exoffc_core.runtime.telemetry import ROW_WIDTH, Telemetry, TelemetryRing, ring_capacity
from exoffc_core.safety.supervise import SafetyLimits
from exoffc_core.sim.patient import PatientModel
from exoffc_core.sim.simulated_leg import SimulatedLeg


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Everything needed to build a simulated session (picklable, so it can cross a process boundary)."""

    gains: FieldGains = dataclasses.field(default_factory=FieldGains)
    patient: PatientModel = dataclasses.field(default_factory=PatientModel)
    q0: tuple[float, float] = (2.9670597283903604, 0.4363323129985824)
    """Start pose [rad] (default (170°, 25°))."""
    mode: Mode = "adaptive"
    a_hat0: tuple[float, ...] | None = None
    speed_group: str = "Free"
    rate_hz: float = 1000.0
    speed_factor: float = 1.0
    history_seconds: float = 60.0
    torque_limit: float = 100.0
    orphan_grace: float = 5.0
    """[s] the loop process stays up at zero torque after its client is gone."""
    realtime_priority: int | None = None
    """SCHED_FIFO priority for the loop thread (None: normal). ``ProcessClient`` asks for ``realtime.LOOP_PRIORITY``."""
    ramp_seconds: float = 1.0
    """[s] gains and assistance levels reach newly set values over at least this (0: at the next tick)."""
    safety: SafetyLimits | None = None
    """The supervisor's limits (None: ``SafetyLimits`` defaults with ``torque_limit`` on both joints)."""
    hardware: str | None = None
    """``"host:port"`` of the exoskeleton (or ``exoffc emulate``) over UDP; None: the simulated leg."""
    path: PathChoice | None = None
    """The desired path (None: the normative ``speed_group``, regularized)."""
    start_paused: bool = False
    """Build the loop paused (a session loaded from a preset waits for Start)."""
    progression: ProgressionSettings | None = None
    """Progressive assistance's settings, for when the holder turns it on (None: the defaults)."""
    start_progression: bool = False
    """Progressive assistance on from the first tick (a study's replay: the batched loop's schedule)."""
    catch_cycles: CatchSettings | None = None
    """Catch cycles' settings, for when the holder turns them on (None: the defaults)."""

    def path_choice(self) -> PathChoice:
        return self.path if self.path is not None else PathChoice(speed_group=self.speed_group)

    def safety_limits(self) -> SafetyLimits:
        return self.safety if self.safety is not None else SafetyLimits(torque_limit=(self.torque_limit,) * 2)

    def build_path(self) -> GaitPath:
        params = self.patient.leg_params()
        return build_path(self.path_choice(), params.thigh_length, params.shank_length)


LOCKSTEP_REPLY_TIMEOUT = 0.1
"""[s] how long a tick waits for a lockstep device's reply (the watchdog then counts ticks)."""


_HOSTNAME = re.compile(
    r"^(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$"
)


def parse_address(address: str) -> tuple[str, int]:
    """``"host:port"`` → (host, port), host an IPv4 address or a host name (``HardwareLink`` speaks
    IPv4); ``InvalidParameter`` saying which part is wrong otherwise."""
    text = str(address).strip()
    host, sep, port = text.rpartition(":")
    if not sep:
        raise InvalidParameter(f"expected host:port (e.g. 127.0.0.1:9000), got {text!r}")
    if not host or not (_is_ipv4(host) or _HOSTNAME.match(host)):
        raise InvalidParameter(f"host must be an IPv4 address or a host name, got {host!r}")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise InvalidParameter(f"port must be a whole number in 1–65535, got {port!r}")
    return host, int(port)


def _is_ipv4(host: str) -> bool:
    try:
        return isinstance(ipaddress.ip_address(host), ipaddress.IPv4Address)
    except ValueError:
        return False


def build_loop(config: LoopConfig, clock=None, plant: Plant | None = None) -> ControlLoop:
    """The plant (the simulated leg, or the hardware link), its reference path, the controller and the loop.

    ``plant``: another simulated plant to drive instead of ``SimulatedLeg`` (e.g. the MuJoCo leg of
    ``benchmarks/mujoco_leg.py``); its ``true_parameters()`` gives a ("known" mode, telemetry).
    """
    path = config.build_path()
    if plant is not None:
        if config.hardware is not None:
            raise InvalidParameter("a plant given to build_loop replaces the simulated leg; not with hardware")
        true_theta = plant.true_parameters()
    elif config.hardware is not None:
        if config.mode == "known":
            raise InvalidParameter("mode 'known' needs the true parameters: simulation only")
        from exoffc_core.hardware.link import HardwareLink  # here: the simulated session needs no socket code

        host, port = parse_address(config.hardware)
        plant = HardwareLink(host, port, rate_hz=config.rate_hz)
        if plant.lockstep:
            # The device waits for each command, so its time is ticks: wait for every reply rather
            # than count a slow one as lost (two busy cores must not fault a CI run).
            plant.reply_timeout = max(plant.reply_timeout, LOCKSTEP_REPLY_TIMEOUT)
        true_theta = None
    else:
        plant = SimulatedLeg(
            path, config.patient, config.rate_hz, np.asarray(config.q0),
            default_cycle_time=config.gains.cycle_time(path.length),
        )  # fmt: skip
        true_theta = plant.theta
    ctrl = AdaptiveFFC(
        path,
        gains=config.gains,
        mode=config.mode,
        a_hat0=None if config.a_hat0 is None else np.asarray(config.a_hat0),
        true_theta=true_theta,
    )
    ctrl.on_hardware = config.hardware is not None  # forgetting only where the gain set allows it on hardware
    try:
        loop = ControlLoop(
            plant, ctrl, rate_hz=config.rate_hz, clock=clock, speed_factor=config.speed_factor,
            history_seconds=config.history_seconds, realtime_priority=config.realtime_priority,
            ramp_seconds=config.ramp_seconds, safety_limits=config.safety_limits(),
        )  # fmt: skip
    except Exception:
        plant.close()
        raise
    loop.paused = config.start_paused
    loop.path_choice = config.path_choice()
    if config.progression is not None:
        loop.progression_settings = config.progression
    if config.start_progression:
        progression_loop.execute(loop, C.StartProgression())
    if config.catch_cycles is not None:
        loop.catch_settings = config.catch_cycles
    return loop


class InThreadClient:
    """The loop on a thread of this process."""

    def __init__(self, loop: ControlLoop, start: bool = True) -> None:
        self.loop = loop
        if start:
            loop.start()

    def submit(self, command: C.Command, timeout: float = 5.0) -> C.CommandResult:
        if not self.loop.running:
            return C.CommandResult(False, "the loop is not running")
        return self.loop.submit(command).result(timeout)

    def latest(self) -> Telemetry | None:
        return self.loop.latest()

    def history(self, seconds: float | None = None, stride: int = 1) -> np.ndarray:
        return self.loop.history(seconds, stride)

    def rows_since(self, start: int) -> tuple[int, np.ndarray]:
        """``TelemetryRing.rows_since`` of the loop's ring."""
        return self.loop.ring.rows_since(start)

    def cycles(self, seconds: float | None = None) -> list[CycleMetrics]:
        """Per-cycle metrics of the gait cycles completed within the last ``seconds`` of telemetry."""
        return cycles_from_history(self.history(seconds), self.loop.controller.path.length, self.loop.period)

    def query(self, name: str, *args, timeout: float = 5.0) -> object:
        """``ControlLoop.query``: "status", "cycles", "events", "settings"."""
        return self.loop.query(name, *args)

    def close(self) -> None:
        self.loop.stop()

    def __enter__(self) -> InThreadClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _shm_size(window_rows: int) -> int:
    return 8 + 8 * ring_capacity(window_rows) * ROW_WIDTH


def _ring_on(shm: shared_memory.SharedMemory, window_rows: int) -> TelemetryRing:
    counter = np.ndarray((1,), dtype=np.int64, buffer=shm.buf, offset=0)
    rows = np.ndarray((ring_capacity(window_rows), ROW_WIDTH), dtype=np.float64, buffer=shm.buf, offset=8)
    return TelemetryRing(window_rows, buffer=rows, counter=counter)


RELAY_WAIT_S = 0.1
"""[s] the longest the loop process's relay thread waits in one poll of the pipe."""


def relay(loop: ControlLoop, conn, timeout: float) -> str:
    """Pass at most one message from the client to the loop; "ok", "stop", or "lost" (pipe closed).

    On "lost" the loop's fault is latched at once, so its next tick commands zero torque.
    """
    try:
        if not conn.poll(timeout):
            return "ok"
        kind, payload = conn.recv()
    except (EOFError, OSError):
        loop.fault = "client lost: the controlling process went away"
        return "lost"
    if kind == "stop":
        return "stop"
    try:
        if kind == "command":
            request_id, command = payload
            conn.send(("result", (request_id, loop.submit(command).result(5.0))))
        elif kind == "query":
            request_id, name, args = payload
            try:
                answer: object = loop.query(name, *args)
            except Exception as exc:  # a bad question is answered, never fatal to the loop
                answer = ExoffcError(f"query {name!r} failed: {exc}")
            conn.send(("result", (request_id, answer)))
    except (OSError, BrokenPipeError):
        loop.fault = "client lost: the controlling process went away"
        return "lost"
    return "ok"


def _terminate(signum, frame) -> None:
    # Unwind through _serve's finally (zero torque), quietly: a SIGTERM to the whole process group stops the client
    # too, and when this process alone is stopped the client says so ("the control loop process ended").
    raise SystemExit(0)


def _serve(config: LoopConfig, shm_name: str, conn) -> None:
    """The loop process: build the loop, publish into shared memory, relay commands until told to stop."""
    # A spawned child shares its parent's resource tracker: the segment stays registered there, so
    # it is unlinked by the parent's close(), or by the tracker once both processes are gone
    # (after a kill -9 of the client, when this process exits).
    # Ctrl-C in a terminal (SIGINT to the whole process group) is the client's to act on: it stops this process by
    # its pipe, and a client that dies closes the pipe, which stops it too ("lost"). A KeyboardInterrupt here would
    # only print a traceback over the client's orderly stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    shm = shared_memory.SharedMemory(name=shm_name)
    window = max(1, round(config.history_seconds * config.rate_hz))
    try:
        loop = build_loop(config)
    except Exception as exc:  # e.g. no device at the hardware address: say why, do not die silently
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        shm.close()
        return
    loop.ring = _ring_on(shm, window)
    # SIGTERM (what multiprocessing sends a daemonic child at exit, and what an operator sends)
    # unwinds through the finally below, so the last torque is zero.
    signal.signal(signal.SIGTERM, _terminate)
    loop.start()
    conn.send(("ready", None))
    try:
        # The relay sleeps in poll until a message or the pipe's end arrives (poll returns at once for
        # either); a short timeout would only wake this thread, and take the GIL from the loop's, for nothing.
        while (status := relay(loop, conn, RELAY_WAIT_S)) == "ok":
            pass
        if status == "lost":
            time.sleep(config.orphan_grace)
    finally:
        loop.stop()
        del loop.ring
        shm.close()


_GONE, _LATE = object(), object()
GONE_JOIN_S = 0.5
"""[s] how long a client whose loop process went away waits for it to be reaped, to say how it ended."""


class ProcessClient:
    """The loop in a process of its own (how the dashboard runs it).

    Args:
        config: What to build in the loop process.
        start_timeout: Seconds to wait for the loop process to come up.
    """

    def __init__(self, config: LoopConfig, start_timeout: float = 60.0) -> None:
        if config.realtime_priority is None:
            config = dataclasses.replace(config, realtime_priority=LOOP_PRIORITY)
        self.config = config
        self.path_length = config.build_path().length
        """L [m] of the loop's reference path (for per-cycle metrics from the telemetry)."""
        self.window = max(1, round(config.history_seconds * config.rate_hz))
        self._shm = shared_memory.SharedMemory(create=True, size=_shm_size(self.window))
        buf = self._shm.buf
        assert buf is not None, "a created shared memory block has a buffer"
        buf[:8] = bytes(8)
        self.ring = _ring_on(self._shm, self.window)
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(config, self._shm.name, child), name="exoffc-loop", daemon=True)
        self.process.start()
        child.close()
        self._lock = threading.Lock()
        self._request = 0
        self._waited_for_end = False
        # Before multiprocessing's own exit hook terminates the child: close cleanly, torque zero.
        atexit.register(self.close)
        try:
            if not self._conn.poll(start_timeout):
                raise EOFError
            kind, detail = self._conn.recv()
        except (EOFError, OSError):
            self.close()
            raise ExoffcError(
                "the loop process did not start (see its error above; scripts that start it need an "
                "`if __name__ == '__main__':` guard, as multiprocessing's spawn requires)"
            ) from None
        if kind == "error":
            self.close()
            raise ExoffcError(f"the loop could not be built: {detail}")

    @property
    def shm_name(self) -> str:
        return self._shm.name

    def submit(self, command: C.Command, timeout: float = 5.0) -> C.CommandResult:
        answer = self._ask("command", lambda rid: (rid, command), timeout)
        if answer is _GONE:
            return C.CommandResult(False, self.gone())
        if answer is _LATE:
            return C.CommandResult(False, "the loop process did not answer in time: the command may still be applied")
        return answer  # type: ignore[return-value]  # the pipe's answer to a command is a CommandResult

    def query(self, name: str, *args, timeout: float = 5.0) -> object:
        """``ControlLoop.query`` in the loop process: "status", "cycles", "events", "settings"."""
        answer = self._ask("query", lambda rid: (rid, name, args), timeout)
        if answer is _GONE:
            raise ExoffcError(self.gone())
        if answer is _LATE:
            raise ExoffcError(f"the loop process did not answer the query {name!r} in time")
        if isinstance(answer, ExoffcError):
            raise answer
        return answer

    def gone(self) -> str:
        """Why the loop process cannot be asked, with how it ended as far as this process can tell: an orderly end
        (exit code 0: SIGTERM, as a service manager sends the whole group, or its client's stop) reads otherwise
        than a kill."""
        if self._conn is None:
            return "the loop process client is closed"
        # Its pipe closes as it exits: let it be reaped, waiting once (a caller asking again does not wait again).
        self.process.join(timeout=0.0 if self._waited_for_end else GONE_JOIN_S)
        self._waited_for_end = True
        code = self.process.exitcode
        if code == 0:
            return "the loop process is gone: it ended in order, exit code 0, torque zero"
        if code is not None and code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            return f"the loop process is gone: it was killed by {name}"
        if code is not None:
            return f"the loop process is gone: it ended with exit code {code}"
        return "the loop process is gone (its pipe closed)"

    def _ask(self, kind: str, payload, timeout: float) -> object:
        with self._lock:
            if self._conn is None:
                return _GONE
            try:
                self._request += 1
                self._conn.send((kind, payload(self._request)))
                deadline = time.monotonic() + timeout
                while self._conn.poll(max(0.0, deadline - time.monotonic())):
                    _, (request_id, result) = self._conn.recv()
                    if request_id == self._request:
                        return result
                    # a late answer to an earlier request that had timed out: drop it
                return _LATE
            except (EOFError, OSError, BrokenPipeError):
                return _GONE

    def latest(self) -> Telemetry | None:
        return self._ring().latest()

    def history(self, seconds: float | None = None, stride: int = 1) -> np.ndarray:
        """Telemetry rows of the last ``seconds`` (every ``stride``-th, the newest kept), oldest first."""
        return self._ring().history(None if seconds is None else round(seconds * self.config.rate_hz), stride)

    def rows_since(self, start: int) -> tuple[int, np.ndarray]:
        """``TelemetryRing.rows_since`` of the shared ring."""
        return self._ring().rows_since(start)

    def cycles(self, seconds: float | None = None) -> list[CycleMetrics]:
        """Per-cycle metrics of the gait cycles completed within the last ``seconds`` of telemetry."""
        return cycles_from_history(self.history(seconds), self.path_length, 1.0 / self.config.rate_hz)

    def _ring(self) -> TelemetryRing:
        ring = getattr(self, "ring", None)
        if ring is None:
            raise ExoffcError("the loop process client is closed: no telemetry")
        return ring

    def close(self) -> None:
        """Stop the loop process (zero torque) and free the shared memory. Idempotent."""
        atexit.unregister(self.close)
        if self._conn is not None:
            try:
                self._conn.send(("stop", None))
            except (OSError, BrokenPipeError):
                pass
            self.process.join(timeout=10.0)
            if self.process.is_alive():
                self.process.kill()
                self.process.join()
            self._conn.close()
            self._conn = None  # type: ignore[assignment]  # closed: no connection from here on
            del self.ring
            self._shm.close()
            self._shm.unlink()

    def __enter__(self) -> ProcessClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
