"""Faults the device emulator injects into its state frames on the wire (``FaultInjection``, ``WireFaults``).

The host link sees them as a real network or device would produce them: lost, late, doubled,
reordered, corrupted, frozen or foreign-session frames, a silent or dead device, an encoder
fault (NaN), a torque sensor failing silently (NaN) or a pressed stop button.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import random
import socket
import threading
import time
from collections import Counter

from pydantic import BaseModel, ConfigDict, Field, field_validator

from exoffc_core.hardware import protocol as hp

__all__ = ["FaultInjection", "WireFaults"]

REORDER_HOLD = 0.010
"""[s] a frame held back for reordering goes out alone after this long without a next one."""


class FaultInjection(BaseModel):
    """Faults the emulator injects (all off by default). Validated, immutable."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    drop_pct: float = Field(0.0, ge=0.0, le=100.0)
    """Percentage of state frames lost on the wire (their seq is used up: the host sees a gap)."""
    delay_s: float = Field(0.0, ge=0.0, le=10.0)
    """Extra delay of every state frame [s]."""
    duplicate_pct: float = Field(0.0, ge=0.0, le=100.0)
    """Percentage of state frames sent twice."""
    reorder_pct: float = Field(0.0, ge=0.0, le=100.0)
    """Percentage of state frames held back and sent after the next one."""
    corrupt_pct: float = Field(0.0, ge=0.0, le=100.0)
    """Percentage of state frames with one bit flipped (the host's CRC check rejects them)."""
    wrong_session_pct: float = Field(0.0, ge=0.0, le=100.0)
    """Percentage of state frames sent with another session id (a device left over from another session)."""
    freeze: bool = False
    """Repeat the last state frame sent, byte for byte, instead of new ones (the leg still moves)."""
    silent: bool = False
    """Accept frames (the leg moves, the watchdog is fed) but send nothing, not even a CONFIG."""
    die: bool = False
    """Stop the emulator: its thread ends and its socket closes."""
    nan: bool = False
    """Send NaN for q (an encoder fault: FAULT_ENCODER set, zero torque, latched)."""
    nan_torque: bool = False
    """Send NaN for tau_measured with no fault bit (a torque sensor that fails silently: only the host's judgement
    of the state catches it, NONFINITE_STATE)."""
    stop_button: bool = False
    """The device's stop button is pressed (STATUS_STOP_BUTTON, zero torque, latched)."""
    seed: int | None = None
    """Seed of the fault dice (None: fresh entropy)."""

    @field_validator("delay_s")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("delay_s must be finite")
        return v


class WireFaults:
    """Sends the emulator's frames through the injected faults, and holds the delayed ones.

    Counts what it did in ``counters`` (``dropped``, ``corrupted``, ``duplicated``, ``reordered``,
    ``wrong_session``, ``silent``, ``sent``, ``send_error``). Used by the emulator's thread only,
    except ``set``, which any thread may call.
    """

    def __init__(self, faults: FaultInjection, counters: Counter[str]) -> None:
        self.faults = faults
        self.counters = counters
        self._rng = random.Random(faults.seed)
        self._lock = threading.Lock()
        self._last: bytes | None = None
        self._held: tuple[bytes, tuple, float] | None = None
        self._pending: list[tuple[float, int, bytes, tuple]] = []
        self._n = 0

    def set(self, faults: FaultInjection | None = None, **changes: object) -> FaultInjection:
        """Replace the faults (a ``FaultInjection``), or change some of them by keyword; validated."""
        base = faults if faults is not None else self.faults
        new = FaultInjection.model_validate({**base.model_dump(), **changes})
        with self._lock:
            if new.seed != self.faults.seed or faults is not None:
                self._rng = random.Random(new.seed)
            self.faults = new
        return new

    def _roll(self, pct: float) -> bool:
        return bool(pct) and self._rng.random() * 100.0 < pct

    def reply(self, sock: socket.socket, frame: hp.StateFrame, addr: tuple, now: float) -> None:
        """Send ``frame`` to ``addr`` through the faults."""
        f = self.faults
        with self._lock:
            if f.wrong_session_pct and self._roll(f.wrong_session_pct):
                frame = dataclasses.replace(frame, session_id=frame.session_id % (hp.SEQ_MODULUS - 1) + 1)
                self.counters["wrong_session"] += 1
            if f.freeze and self._last is not None:
                data = self._last  # the device's counter runs on; the wire repeats the old bytes
            else:
                data = self._last = hp.encode_state(frame)
            if f.silent:
                self.counters["silent"] += 1
                return
            if self._roll(f.drop_pct):
                self.counters["dropped"] += 1
                return
            if self._roll(f.corrupt_pct):
                b = bytearray(data)
                b[self._rng.randrange(len(b))] ^= 1 << self._rng.randrange(8)
                data = bytes(b)
                self.counters["corrupted"] += 1
            copies = 2 if self._roll(f.duplicate_pct) else 1
            if copies == 2:
                self.counters["duplicated"] += 1
            reorder = self._held is None and self._roll(f.reorder_pct)
        if reorder:
            self.counters["reordered"] += 1
            self._held = (data, addr, now)
            return
        for _ in range(copies):
            self.send(sock, data, addr, now + f.delay_s)
        if self._held is not None:
            held, held_addr, _ = self._held
            self._held = None
            self.send(sock, held, held_addr, now + f.delay_s)

    def send(self, sock: socket.socket, data: bytes, addr: tuple, due: float) -> None:
        """Send now, or at ``due`` (monotonic [s]) if that is later than now."""
        if due > time.monotonic():
            self._n += 1
            heapq.heappush(self._pending, (due, self._n, data, addr))
            return
        try:
            sock.sendto(data, addr)
            self.counters["sent"] += 1
        except OSError:
            self.counters["send_error"] += 1

    def flush(self, sock: socket.socket, now: float) -> None:
        """Send the delayed frames that are due, and a held (reordered) frame that waited too long."""
        while self._pending and self._pending[0][0] <= now:
            _, _, data, addr = heapq.heappop(self._pending)
            self.send(sock, data, addr, 0.0)
        if self._held is not None and now - self._held[2] > REORDER_HOLD:
            data, addr, _ = self._held
            self._held = None
            self.send(sock, data, addr, 0.0)

    def next_due(self, now: float) -> float:
        """How long until ``flush`` has something to do [s] (inf: nothing pending)."""
        due = math.inf
        if self._pending:
            due = self._pending[0][0] - now
        if self._held is not None:
            due = min(due, self._held[2] + REORDER_HOLD - now)
        return max(0.0, due)
