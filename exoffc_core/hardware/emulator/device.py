"""A device emulator: the simulated leg behind the UDP wire protocol, version 3 (docs/hardware-protocol.md).

``Emulator`` binds a UDP socket and serves a ``SimulatedLeg`` from a thread of this process;
``emulator_cli`` runs it as a process (``exoffc emulate``). A session opens with the host's
HELLO (the device adopts its session id and answers with its CONFIG); frames of another session
are counted (``counters["session"]``) and dropped. A new hello starts a new session: torque off,
enable cleared, baselines reset, and the device latched until a frame with enable low.

Two modes (``lockstep``):

- **Lockstep** (CI's convergence test): each accepted command holds its torque (zero unless
  enabled, no stop, nothing latched) for one period, advances the leg by exactly one period and
  is answered with one state frame. A heartbeat does not advance the leg and is answered with the
  current state (the device clock then moves by 1 µs, so each state's timestamp is newer). The
  device watchdog runs on the wall clock.
- **Free-running** (the default): a tick thread at ``rate_hz`` with deadline scheduling on the
  device clock (device time = ticks × period, from the first hello; behind the wall clock it
  catches up by running ticks back to back, as firmware would). Each tick checks the watchdog on
  the device clock, applies the held torque for one period and sends one state frame to the
  address the hello came from. Commands only update the held torque.

The device watchdog (both modes): no valid command or heartbeat for ``DEVICE_COMMAND_TIMEOUT``
→ torque off, ``FAULT_COMMAND_TIMEOUT`` and the latch, recorded in ``watchdog_trips`` as (device
time of the last valid frame, device time of the trip) [µs]. Free-running, frames are stamped on
arrival with the device clock's wall-locked value (a receive interrupt's timer), so a trip comes
at the first tick more than the timeout after the last valid frame: within timeout + one period. The latch
clears only on an accepted frame with enable and stop low; torque returns with a later enable.

The leg is simulated in the FORMULATION convention; the device's channels (``joint_order``,
``signs``, ``offsets``) are applied to every frame, as a real device's would be, and reported in
its CONFIG. ``FaultInjection`` acts on the state frames on the wire (``set_faults`` at run time).
"""

from __future__ import annotations

import dataclasses
import math
import select
import socket
import threading
import time
from collections import Counter
from collections.abc import Sequence

import numpy as np

from exoffc_core.control.gains import FieldGains
from exoffc_core.hardware import device_config as dc
from exoffc_core.hardware import protocol as hp
from exoffc_core.hardware.device_limits import DEVICE_RANGE_DEG, DEVICE_TORQUE_LIMIT
from exoffc_core.hardware.emulator.faults import FaultInjection, WireFaults
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.sim.patient import PatientModel
from exoffc_core.sim.simulated_leg import SimulatedLeg

__all__ = ["Emulator", "FaultInjection"]

Q0 = (math.radians(170.0), math.radians(25.0))
Q_MIN = tuple(math.radians(r[0]) for r in DEVICE_RANGE_DEG)
Q_MAX = tuple(math.radians(r[1]) for r in DEVICE_RANGE_DEG)


EMULATOR_STATE_GAP = 0.1
"""[s] the gap between its state frames the emulator declares in its CONFIG: a desktop process, not a real-time
controller. On this project's 2-core test machine its stream had gaps of up to 13 ms in 30 s with two CPU-bound
processes beside it, and 27 gaps over 10 ms in 8 s in a slow phase; 0.1 s is the honest figure, with margin."""


DEFAULT_PATIENT = PatientModel(effort=0.5, passive_damping=1.0)
"""A patient who walks with half the healthy gait torque, with some joint damping: the leg stays in
its range while the device is disarmed (a passive, undamped leg would swing on for ever). The
device's range (``q_min``, ``q_max``) is mechanical: the leg stops at its ends, so a disarmed knee
that straightens rests at 0, not in hyperextension, where an Arm would latch ROM_PAST."""


class Emulator:
    """The simulated leg served over UDP from a background thread (started by the constructor).

    Args:
        port: UDP port to listen on (0: a free one; read ``port`` after construction).
        host: Address to bind.
        patient: The simulated patient (default ``DEFAULT_PATIENT``).
        q0: Initial joint angles, FORMULATION [rad].
        rate_hz: Device rate [Hz].
        faults: Injected faults (``set_faults`` changes them while running).
        lockstep: Lockstep mode (one state per command) instead of free-running.
        joint_order: The joint each device channel carries (channel 0, channel 1).
        signs: Per channel, +1 or −1 (q_formulation = sign · q_device + offset).
        offsets: Per channel [rad].
        q_min, q_max: The device's joint range, FORMULATION, hip first [rad]: its mechanical end stops.
        torque_limit: The device's torque limits, hip first [N·m].
        command_timeout: The device watchdog's T_dev [s] (``DEVICE_COMMAND_TIMEOUT``). Only a test of
            something other than the watchdog loosens it (a lockstep leg stands still between
            commands, so there a host's pause moves nothing; on a loaded machine it would trip).
            In its CONFIG, so 0.02–1 s (``device_config.COMMAND_TIMEOUT_RANGE``).
        state_gap: The longest gap between its state frames it declares in its CONFIG [s] (None:
            ``EMULATOR_STATE_GAP`` free-running, 0 lockstep: a lockstep device answers each command at once, and
            the host waits for that reply, so a late one costs wall time, not a gap in the device's time).
    """

    def __init__(
        self,
        port: int = 0,
        host: str = "127.0.0.1",
        patient: PatientModel | None = None,
        q0: Sequence[float] = Q0,
        rate_hz: float = 1000.0,
        faults: FaultInjection | None = None,
        lockstep: bool = False,
        joint_order: Sequence[str] = ("hip", "knee"),
        signs: Sequence[int] = (1, 1),
        offsets: Sequence[float] = (0.0, 0.0),
        q_min: Sequence[float] = Q_MIN,
        q_max: Sequence[float] = Q_MAX,
        torque_limit: Sequence[float] = DEVICE_TORQUE_LIMIT,
        command_timeout: float = hp.DEVICE_COMMAND_TIMEOUT,
        state_gap: float | None = None,
    ) -> None:
        patient = patient if patient is not None else DEFAULT_PATIENT
        gains = FieldGains()
        params = patient.leg_params()
        path = build_path(PathChoice(), params.thigh_length, params.shank_length)
        self.leg = SimulatedLeg(
            path,
            patient,
            rate_hz,
            np.array([float(x) for x in q0]),
            default_cycle_time=gains.cycle_time(path.length),
            end_stops=(np.array([float(x) for x in q_min]), np.array([float(x) for x in q_max])),
        )
        self.lockstep = bool(lockstep)
        self.period = 1.0 / rate_hz
        if not (math.isfinite(command_timeout) and command_timeout > 0):
            raise ValueError(f"command_timeout must be a positive time [s], got {command_timeout!r}")
        self.command_timeout = float(command_timeout)
        self._timeout_us = round(command_timeout * 1e6)
        self.mapping = dc.DeviceConfig.from_formulation(
            1, "lockstep" if lockstep else "free-running", rate_hz, q_min, q_max, torque_limit,
            tuple(joint_order), tuple(signs), tuple(offsets), command_timeout=command_timeout,
            state_gap=(0.0 if lockstep else EMULATOR_STATE_GAP) if state_gap is None else state_gap,
        )  # fmt: skip
        """The device's CONFIG, but for its session id and clock (``config`` has those)."""
        self.counters: Counter[str] = Counter()
        self.wire = WireFaults(faults if faults is not None else FaultInjection(), self.counters)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        self.host, self.port = self._sock.getsockname()[:2]
        # Device state (the tick thread's; tests read it).
        self.session_id: int | None = None
        self.host_addr: tuple | None = None
        self.ticks = 0
        """Free-running: ticks run since the first hello (device time = ticks × period)."""
        self.latched = False
        self.fault_bits = 0
        self.enabled = False
        self.applied_tau: tuple[float, float] = (0.0, 0.0)
        """The torque the drives apply now, by device channel [N·m] (tau_measured in the state frames)."""
        self.watchdog_trips: list[tuple[int, int]] = []
        """Each trip of the device watchdog: (device time of the last valid frame, device time of the trip) [µs]."""
        self._held = (0.0, 0.0)  # free-running: the torque of the last accepted command, device frame
        self._seq = 0
        self._hb_us = 0
        self._echo = (0, 0)
        self._last_seq: int | None = None
        self._last_host_us: int | None = None
        self._last_valid: float | None = None  # lockstep: wall clock of the last valid frame
        self._last_valid_us: int | None = None  # device clock of the last valid frame
        self._t0: float | None = None  # free-running: wall clock of device tick 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"exoffc-emulator:{self.port}", daemon=True)
        self._thread.start()

    # -- public ---------------------------------------------------------------------------------

    @property
    def faults(self) -> FaultInjection:
        return self.wire.faults

    def set_faults(self, faults: FaultInjection | None = None, **changes: object) -> FaultInjection:
        """Replace the injected faults (a ``FaultInjection``), or change some of them by keyword."""
        return self.wire.set(faults, **changes)

    @property
    def config(self) -> dc.DeviceConfig:
        """The CONFIG this device sends (session id 1 before any hello)."""
        return dataclasses.replace(self.mapping, session_id=self.session_id or 1, device_time_us=self.device_time_us())

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def device_time_us(self) -> int:
        if self.lockstep:
            return round(self.leg.t * 1e6) + self._hb_us
        return round(self.ticks * 1e6 / self.mapping.rate_hz)

    def status(self) -> dict:
        """A JSON-friendly summary (``exoffc emulate``'s ``status`` command prints it)."""
        return {
            "mode": self.mapping.mode, "session_id": self.session_id, "device_time_us": self.device_time_us(),
            "enabled": self.enabled, "latched": self.latched, "fault_bits": self.fault_bits,
            "applied_tau": list(self.applied_tau), "watchdog_trips": [list(t) for t in self.watchdog_trips],
            "counters": dict(self.counters), "faults": self.faults.model_dump(),
        }  # fmt: skip

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def close(self) -> None:
        """Stop the thread and close the socket (idempotent)."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(2.0)
        try:
            self._sock.close()
        except OSError:
            pass

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the device ----------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            while not self._stop.is_set() and not self.faults.die:
                now = time.monotonic()
                self.wire.flush(self._sock, now)
                if self.lockstep:
                    self._drain()  # first: frames waiting while this thread was not scheduled are not late
                    self._watchdog(time.monotonic())
                    wait = 0.001 if self._last_valid is not None else 0.02
                elif self._t0 is not None:
                    due = self._t0 + (self.ticks + 1) * self.period
                    if now >= due:  # on time or behind: tick now, back to back while behind
                        self._drain()
                        self._tick()
                        continue
                    wait = due - now
                else:
                    wait = 0.02  # no session yet: nothing to time
                wait = min(wait, self.wire.next_due(now))
                try:
                    ready, _, _ = select.select([self._sock], [], [], max(0.0, wait))
                except (OSError, ValueError):
                    break
                if ready:
                    self._drain()
        finally:
            try:
                self._sock.close()
            except OSError:
                pass

    def _drain(self) -> None:
        for _ in range(64):  # bounded: a flood cannot starve the ticks
            try:
                data, addr = self._sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable from a host that died: keep serving
                self.counters["recv_error"] += 1
                return
            self._receive(data, addr)

    def _trip(self) -> None:
        self.latched = True
        self.enabled = False
        self._held = self.applied_tau = (0.0, 0.0)
        self.fault_bits |= hp.FAULT_COMMAND_TIMEOUT
        self.counters["watchdog"] += 1
        self.watchdog_trips.append((self._last_valid_us or 0, self.device_time_us()))
        self._last_valid = self._last_valid_us = None  # disarmed until the next valid frame: a new baseline
        self._last_seq = self._last_host_us = None

    def _watchdog(self, now: float) -> None:
        if self._last_valid is not None and now - self._last_valid > self.command_timeout:
            self._trip()

    def _tick(self) -> None:
        """One free-running period: watchdog (device clock), hold the torque for one period, send a state."""
        if self._last_valid_us is not None and self.device_time_us() - self._last_valid_us > self._timeout_us:
            self._trip()
        self._causes()
        self.applied_tau = self._held if self.enabled else (0.0, 0.0)
        self.leg.apply(np.array(self.mapping.to_formulation(self.applied_tau, offset=False)))
        self._end_stop_switches()
        self.ticks += 1
        if self.host_addr is not None:
            self._send_state(self.host_addr)

    def _causes(self) -> None:
        """Latch while a device-side cause holds (the stop button, an encoder fault)."""
        f = self.faults
        if f.stop_button or f.nan:
            self.latched = True
            self.enabled = False

    def _end_stop_switches(self) -> None:
        """The hard end-stop switches: a joint on its end stop (its CONFIG's range) while the drives are on latches
        FAULT_JOINT_LIMIT, zero torque until a fresh enable edge, as the protocol document says. A disarmed leg may
        rest on a stop (a straight knee): that is no fault, and Arm is the host's to refuse there (ROM_PAST)."""
        if not self.enabled:
            return
        stops = self.leg.end_stops
        assert stops is not None, "the emulator's leg is built with its end stops"
        q, (lo, hi) = self.leg.x[0:2], stops
        if q[0] <= lo[0] or q[1] <= lo[1] or q[0] >= hi[0] or q[1] >= hi[1]:
            self.fault_bits |= hp.FAULT_JOINT_LIMIT
            self.latched, self.enabled = True, False
            self._held = self.applied_tau = (0.0, 0.0)  # the drives off now: the state frame measures no torque
            self.counters["end_stop"] += 1

    def _valid(self) -> None:
        now = time.monotonic()
        if self.lockstep:
            self._last_valid = now
        elif self._t0 is not None:
            # Stamped on arrival by the device's timer, as a receive interrupt would: when the tick
            # thread lags (and catches up), frames that waited in the socket do not look late.
            self._last_valid_us = max(self.device_time_us(), round((now - self._t0) * 1e6))
            return
        self._last_valid_us = self.device_time_us()

    def _receive(self, data: bytes, addr: tuple) -> None:
        if bytes(data[:4]) == hp.HELLO_MAGIC:
            self._hello(data, addr)
            return
        try:
            cmd = hp.decode_command(data)
        except hp.ProtocolError as exc:
            self.counters[exc.reason] += 1
            return
        if cmd.session_id == self.session_id and addr != self.host_addr:
            # The session's id from another address: only the host whose HELLO opened the session commands
            # (a new HELLO from another address opens a new session). No reply, no watchdog feed.
            self.counters["foreign"] += 1
            return
        reason = hp.reject_reason(
            cmd.session_id, cmd.seq, cmd.host_time_us, self.session_id, self._last_seq, self._last_host_us
        )
        if reason is not None:
            self.counters[reason] += 1
            return
        self._last_seq, self._last_host_us = cmd.seq, cmd.host_time_us
        self._echo = (cmd.seq, cmd.host_time_us)
        self._valid()
        self.counters["heartbeat" if cmd.heartbeat else "command"] += 1
        if cmd.stop:
            self.latched = True
        elif self.latched and not cmd.enable and not (self.faults.stop_button or self.faults.nan):
            self.latched = False  # every cause is gone: the enable edge's low half
            self.fault_bits = 0
        self.enabled = (not cmd.heartbeat) and cmd.enable and not cmd.stop and not self.latched
        limit = self.mapping.torque_limit
        if self.enabled and not all(abs(cmd.tau[c]) <= limit[c] for c in range(2)):
            # More than the drive may be asked for (its CONFIG's torque_limit): never applied, never clipped
            # silently; the overcurrent fault latches (zero torque until a fresh enable edge).
            self.fault_bits |= hp.FAULT_OVERCURRENT
            self.latched, self.enabled = True, False
            self.counters["over_torque"] += 1
        self._causes()
        self._held = cmd.tau if self.enabled else (0.0, 0.0)
        if not self.lockstep:
            return  # the next tick applies it
        if cmd.heartbeat:
            self._hb_us += 1
            self.applied_tau = (0.0, 0.0)  # a heartbeat keeps the link alive with the drive off: no torque now
        else:
            self.applied_tau = self._held
            self.leg.apply(np.array(self.mapping.to_formulation(self.applied_tau, offset=False)))
            self._end_stop_switches()
        self._send_state(addr)

    def _hello(self, data: bytes, addr: tuple) -> None:
        try:
            hello = dc.decode_hello(data)
        except hp.ProtocolError as exc:
            self.counters[exc.reason] += 1
            return
        if hello.session_id != self.session_id or addr != self.host_addr:  # a new session (a host restarted)
            self.counters["session_start"] += 1
            self.session_id, self.host_addr = hello.session_id, addr
            self.enabled, self.latched = False, True  # torque only after a fresh enable edge
            self._held = self.applied_tau = (0.0, 0.0)
            self._last_seq = self._last_host_us = None
            self._echo = (0, 0)
            if not self.lockstep and self._t0 is None:
                self._t0 = time.monotonic()  # the device clock starts with the first session
            self._valid()
        else:
            self.counters["hello_repeat"] += 1
        if not self.faults.silent:
            self.wire.send(self._sock, dc.encode_config(self.config), addr, time.monotonic())

    def _state_frame(self) -> hp.StateFrame:
        st = self.leg.read()
        m = self.mapping
        q = (math.nan, math.nan) if self.faults.nan else m.to_device(st.q)
        qd = m.to_device(st.qd_true if st.qd_true is not None else (0.0, 0.0), offset=False)
        status = hp.STATUS_CALIBRATED
        status |= hp.STATUS_ENABLED if self.enabled else 0
        status |= hp.STATUS_STOP_LATCHED if self.latched else 0
        status |= hp.STATUS_STOP_BUTTON if self.faults.stop_button else 0
        faults = self.fault_bits | (hp.FAULT_ENCODER if self.faults.nan else 0)
        tau = (math.nan, math.nan) if self.faults.nan_torque else self.applied_tau
        frame = hp.StateFrame(
            self.session_id or 1, self._seq, self.device_time_us(), q, qd, tau,
            self._echo[0], self._echo[1], status, faults,
        )  # fmt: skip
        self._seq = hp.seq_next(self._seq)
        return frame

    def _send_state(self, addr: tuple) -> None:
        self.wire.reply(self._sock, self._state_frame(), addr, time.monotonic())
