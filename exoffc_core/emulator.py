"""A device emulator: the simulated leg behind the UDP wire protocol (docs/hardware-protocol.md).

``Emulator`` binds a UDP socket and serves a ``SimulatedLeg`` from a thread of this process;
``run_emulator`` does the same and blocks (the body of a separate process); ``main(argv)`` is
the command line (``exoffc emulate --port P``, once the CLI wires it).

Device semantics (lock-step: the simulated clock only moves with commands):

- Each accepted **command** frame (kind 0x02) holds its torque (zero unless enable is high, stop
  is low and nothing is latched) for one period, advances the leg by exactly one period
  (``SimulatedLeg.apply``) and replies with one state frame sampled after the step.
- An accepted **heartbeat** does not advance the leg (a zero-torque step would make the leg's
  trajectory depend on how often an idle host sends heartbeats). It is answered with the current
  state; since every state frame must carry a strictly newer timestamp, the device clock is the
  simulated time plus one microsecond per heartbeat answered so far (``device_time_us``), so a
  command still advances it by exactly one period.
- Rejected frames (decoder reasons, duplicate or out-of-order seq, old host timestamp) are
  counted in ``counters`` and get no reply. The first accepted frame sets the baseline, and so
  does the first one after the watchdog tripped.
- The watchdog (armed by the first accepted frame): no accepted frame for
  ``DEVICE_COMMAND_TIMEOUT`` (20 ms, wall clock) → zero torque, ``FAULT_COMMAND_TIMEOUT`` and
  ``STATUS_STOP_LATCHED``. A stop request latches too. The latch clears only on an accepted frame
  with enable and stop low (a heartbeat does); torque returns with a later enable.

``FaultInjection`` acts on the replies (the state frames on the wire), so the host link sees
them as a real network or device would produce them; change it at run time with
``Emulator.set_faults``.
"""

from __future__ import annotations

import argparse
import heapq
import math
import random
import signal
import socket
import select
import threading
import time
from collections import Counter
from typing import Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from . import hardware_protocol as hp
from .gains import FieldGains
from .patient import PatientModel
from .plant import SimulatedLeg

__all__ = ["FaultInjection", "Emulator", "run_emulator", "main"]


class FaultInjection(BaseModel):
    """Faults the emulator injects into its replies (all off by default). Validated, immutable."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    drop_pct: float = Field(0.0, ge=0.0, le=100.0)
    """Percentage of state frames lost on the wire (their seq is used up: the host sees a gap)."""
    delay_s: float = Field(0.0, ge=0.0, le=10.0)
    """Extra delay of every reply [s]."""
    duplicate_pct: float = Field(0.0, ge=0.0, le=100.0)
    """Percentage of state frames sent twice."""
    reorder_pct: float = Field(0.0, ge=0.0, le=100.0)
    """Percentage of state frames held back and sent after the next one."""
    corrupt_pct: float = Field(0.0, ge=0.0, le=100.0)
    """Percentage of state frames with one byte flipped (the host's CRC check rejects them)."""
    freeze: bool = False
    """Repeat the last state frame sent, byte for byte, instead of new ones (the leg still moves)."""
    silent: bool = False
    """Accept commands (the leg moves, the watchdog is fed) but send no reply."""
    die: bool = False
    """Stop the emulator: its thread ends and its socket closes."""
    nan: bool = False
    """Send NaN for q (an encoder fault; FAULT_ENCODER is set as the protocol asks)."""
    seed: int | None = None
    """Seed of the fault dice (None: fresh entropy)."""

    @field_validator("delay_s")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("delay_s must be finite")
        return v


class Emulator:
    """The simulated leg served over UDP from a background thread (started by the constructor).

    Args:
        port: UDP port to listen on (0: a free one; read ``port`` after construction).
        host: Address to bind.
        patient: The simulated patient.
        q0: Initial joint angles [rad].
        rate_hz: Control rate [Hz]: each command advances the leg by 1 / rate_hz.
        faults: Injected faults (``set_faults`` changes them while running).
    """

    def __init__(
        self,
        port: int = 0,
        host: str = "127.0.0.1",
        patient: PatientModel | None = None,
        q0: Sequence[float] = (math.radians(170.0), math.radians(25.0)),
        rate_hz: float = 1000.0,
        faults: FaultInjection | None = None,
    ) -> None:
        from .loop_process import LoopConfig  # here: loop_process imports much of the package

        patient = patient if patient is not None else PatientModel()
        gains = FieldGains()
        config = LoopConfig(gains=gains, patient=patient, q0=tuple(float(x) for x in q0), rate_hz=rate_hz)
        path = config.build_path()
        self.leg = SimulatedLeg(
            path, patient, rate_hz, np.asarray(config.q0, dtype=float), default_cycle_time=path.length / gains.free_speed
        )
        self.period = 1.0 / rate_hz
        self.counters: Counter[str] = Counter()
        self._faults = faults if faults is not None else FaultInjection()
        self._rng = random.Random(self._faults.seed)
        self._lock = threading.Lock()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        self.host, self.port = self._sock.getsockname()[:2]
        # Device state.
        self._seq = 0  # next state seq to use
        self._hb_us = 0  # one µs per heartbeat answered (keeps device_time_us strictly increasing)
        self._last_seq: int | None = None  # baseline of the host's seq and time
        self._last_host_us: int | None = None
        self._last_valid: float | None = None  # wall clock of the last accepted frame (arms the watchdog)
        self.latched = False
        self.faults_bits = 0
        self.enabled = False
        self._last_frame: bytes | None = None
        self._held: tuple[bytes, tuple, float] | None = None  # a reordered frame waiting for the next
        self._pending: list[tuple[float, int, bytes, tuple]] = []  # delayed sends (due, n, data, addr)
        self._n = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"exoffc-emulator:{self.port}", daemon=True)
        self._thread.start()

    # -- public ---------------------------------------------------------------------------------

    @property
    def faults(self) -> FaultInjection:
        return self._faults

    def set_faults(self, faults: FaultInjection | None = None, **changes: object) -> FaultInjection:
        """Replace the injected faults (a ``FaultInjection``), or change some of them by keyword."""
        base = faults if faults is not None else self._faults
        new = FaultInjection.model_validate({**base.model_dump(), **changes})
        with self._lock:
            if new.seed != self._faults.seed or faults is not None:
                self._rng = random.Random(new.seed)
            self._faults = new
        return new

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def device_time_us(self) -> int:
        return round(self.leg.t * 1e6) + self._hb_us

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
            while not self._stop.is_set():
                if self._faults.die:
                    break
                now = time.monotonic()
                self._watchdog(now)
                self._flush(now)
                if self._last_valid is not None and not self.latched or self._pending or self._held:
                    wait = 0.001
                else:
                    wait = 0.02  # idle: nothing to time, wake rarely
                if self._pending:
                    wait = max(0.0, min(wait, self._pending[0][0] - now))
                try:
                    ready, _, _ = select.select([self._sock], [], [], wait)
                except (OSError, ValueError):
                    break
                if not ready:
                    continue
                for _ in range(64):  # drain what is there, bounded
                    try:
                        data, addr = self._sock.recvfrom(2048)
                    except BlockingIOError:
                        break
                    except OSError:
                        break
                    self._receive(data, addr)
        finally:
            try:
                self._sock.close()
            except OSError:
                pass

    def _watchdog(self, now: float) -> None:
        if self._last_valid is not None and now - self._last_valid > hp.DEVICE_COMMAND_TIMEOUT:
            self.latched = True
            self.enabled = False
            self.faults_bits |= hp.FAULT_COMMAND_TIMEOUT
            self.counters["watchdog"] += 1
            self._last_valid = None  # disarmed until the next accepted frame, which sets a new baseline
            self._last_seq = self._last_host_us = None

    def _receive(self, data: bytes, addr: tuple) -> None:
        try:
            cmd = hp.decode_command(data)
        except hp.ProtocolError as exc:
            self.counters[exc.reason] += 1
            return
        if self._last_seq is not None:
            if cmd.seq == self._last_seq:
                self.counters["duplicate"] += 1
                return
            if not hp.seq_newer(cmd.seq, self._last_seq):
                self.counters["out_of_order"] += 1
                return
            if cmd.host_time_us <= self._last_host_us:  # type: ignore[operator]
                self.counters["old_timestamp"] += 1
                return
        self._last_seq, self._last_host_us = cmd.seq, cmd.host_time_us
        self._last_valid = time.monotonic()
        self.counters["heartbeat" if cmd.heartbeat else "command"] += 1
        if cmd.stop:
            self.latched = True
        elif self.latched and not cmd.enable:
            self.latched = False  # every cause is gone in the emulator once the frame arrives
            self.faults_bits = 0
        nan = self._faults.nan
        self.enabled = (not cmd.heartbeat) and cmd.enable and not cmd.stop and not self.latched and not nan
        if cmd.heartbeat:
            self._hb_us += 1
        else:
            self.leg.apply(np.array(cmd.tau) if self.enabled else np.zeros(2))
        self._reply(addr)

    def _state_frame(self) -> hp.StateFrame:
        st = self.leg.read()
        q = (math.nan, math.nan) if self._faults.nan else (float(st.q[0]), float(st.q[1]))
        status = hp.STATUS_CALIBRATED
        if self.enabled:
            status |= hp.STATUS_ENABLED
        if self.latched:
            status |= hp.STATUS_STOP_LATCHED
        faults = self.faults_bits | (hp.FAULT_ENCODER if self._faults.nan else 0)
        qd = st.qd_true if st.qd_true is not None else np.zeros(2)
        frame = hp.StateFrame(
            self._seq, self.device_time_us(), q, (float(qd[0]), float(qd[1])),
            (float(st.tau_measured[0]), float(st.tau_measured[1])), status, faults,
        )  # fmt: skip
        self._seq = hp.seq_next(self._seq)
        return frame

    def _reply(self, addr: tuple) -> None:
        f = self._faults
        with self._lock:
            rng = self._rng
            if f.freeze and self._last_frame is not None:
                self._state_frame()  # the device's counter runs on; the wire repeats the old bytes
                data = self._last_frame
            else:
                data = hp.encode_state(self._state_frame())
                self._last_frame = data
            if f.silent:
                self.counters["silent"] += 1
                return
            if f.drop_pct and rng.random() * 100.0 < f.drop_pct:
                self.counters["dropped"] += 1
                return
            if f.corrupt_pct and rng.random() * 100.0 < f.corrupt_pct:
                b = bytearray(data)
                i = rng.randrange(len(b))
                b[i] ^= 1 << rng.randrange(8)
                data = bytes(b)
                self.counters["corrupted"] += 1
            copies = 2 if f.duplicate_pct and rng.random() * 100.0 < f.duplicate_pct else 1
            if copies == 2:
                self.counters["duplicated"] += 1
            reorder = bool(f.reorder_pct) and self._held is None and rng.random() * 100.0 < f.reorder_pct
        now = time.monotonic()
        if reorder:
            self.counters["reordered"] += 1
            self._held = (data, addr, now)
            return
        for _ in range(copies):
            self._send(data, addr, now + f.delay_s)
        if self._held is not None:
            held, held_addr, _ = self._held
            self._held = None
            self._send(held, held_addr, now + f.delay_s)

    def _send(self, data: bytes, addr: tuple, due: float) -> None:
        if due > time.monotonic():
            self._n += 1
            heapq.heappush(self._pending, (due, self._n, data, addr))
            return
        try:
            self._sock.sendto(data, addr)
            self.counters["sent"] += 1
        except OSError:
            self.counters["send_error"] += 1

    def _flush(self, now: float) -> None:
        while self._pending and self._pending[0][0] <= now:
            _, _, data, addr = heapq.heappop(self._pending)
            self._send(data, addr, 0.0)
        if self._held is not None and now - self._held[2] > 0.010:  # no next frame came: let it go
            data, addr, _ = self._held
            self._held = None
            self._send(data, addr, 0.0)


def run_emulator(
    port: int = 0,
    host: str = "127.0.0.1",
    patient: PatientModel | None = None,
    q0: Sequence[float] = (math.radians(170.0), math.radians(25.0)),
    rate_hz: float = 1000.0,
    faults: FaultInjection | None = None,
    ready=None,
) -> None:
    """Serve the emulator until it dies (``faults.die``), SIGTERM or SIGINT: the body of a process.

    ``ready``, if given, is a ``multiprocessing`` connection or queue that receives the bound port.
    """
    emu = Emulator(port, host, patient, q0, rate_hz, faults)
    done = threading.Event()

    def _stop(signum, frame) -> None:
        done.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop)
        signal.signal(signal.SIGINT, _stop)
    if ready is not None:
        (ready.send if hasattr(ready, "send") else ready.put)(emu.port)
    try:
        while not done.is_set() and emu.alive:
            done.wait(0.2)
    finally:
        emu.close()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="exoffc emulate", description="Serve the simulated leg over the exoffc UDP protocol.")
    p.add_argument("--port", type=int, default=0, help="UDP port (0: a free one, printed)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind")
    p.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    p.add_argument("--drop-pct", type=float, default=0.0)
    p.add_argument("--delay-s", type=float, default=0.0)
    p.add_argument("--duplicate-pct", type=float, default=0.0)
    p.add_argument("--reorder-pct", type=float, default=0.0)
    p.add_argument("--corrupt-pct", type=float, default=0.0)
    p.add_argument("--freeze", action="store_true")
    p.add_argument("--silent", action="store_true")
    p.add_argument("--nan", action="store_true")
    p.add_argument("--seed", type=int, default=None)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``exoffc emulate``: serve until SIGINT/SIGTERM. Returns the exit status."""
    a = _parser().parse_args(argv)
    faults = FaultInjection(
        drop_pct=a.drop_pct, delay_s=a.delay_s, duplicate_pct=a.duplicate_pct, reorder_pct=a.reorder_pct,
        corrupt_pct=a.corrupt_pct, freeze=a.freeze, silent=a.silent, nan=a.nan, seed=a.seed,
    )  # fmt: skip

    class _Announce:
        def put(self, port: int) -> None:
            print(f"exoffc emulator listening on udp://{a.host}:{port}", flush=True)

    run_emulator(a.port, a.host, rate_hz=a.rate, faults=faults, ready=_Announce())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
