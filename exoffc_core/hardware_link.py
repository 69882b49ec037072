"""The host side of the UDP link to the exoskeleton: a ``Plant`` over ``hardware_protocol``.

``HardwareLink(host, port)`` sends one command frame per ``apply`` and waits (bounded: about one
period, ``select`` on a non-blocking socket) for the device's state reply, so the loop gets a
fresh state each tick. Every received datagram is decoded and checked (docs/hardware-protocol.md,
"What a receiver rejects"): decoder reasons, wrong sender, duplicate or out-of-order seq, old
device timestamp. Rejections are counted in ``counters`` by reason; nothing a datagram holds
makes ``read`` or ``apply`` raise. NaN in a decoded state is *not* rejected: ``read`` shows it
and the supervisor faults on it.

Staleness is a pure function of the host clock: ``stale(now)`` is ``now − last_valid_time >
host_state_timeout(period)``, so a supervisor polling it each tick reports a dead device no later
than the timeout plus one polling step.
"""

from __future__ import annotations

import dataclasses
import math
import select
import socket
import time
from collections import Counter, deque

import numpy as np

from . import hardware_protocol as hp
from .errors import ExoffcError
from .plant import PlantState

__all__ = ["HardwareLink", "LinkState", "LinkQuality", "LinkError"]

QUALITY_WINDOW = 1.0
"""[s] window of ``quality()``."""


class LinkError(ExoffcError, ConnectionError):
    """The device did not answer when the link opened, or the link is used after close."""


@dataclasses.dataclass(frozen=True, slots=True)
class LinkState(PlantState):
    """A ``PlantState`` from the device, with the link's fields."""

    qd: np.ndarray | None = None
    """The device's joint rates [rad/s]."""
    seq: int = 0
    device_time_us: int = 0
    status: int = 0
    faults: int = 0
    received_at: float = 0.0
    """Host monotonic time the frame was accepted [s]."""

    def __post_init__(self) -> None:
        PlantState.__post_init__(self)
        if self.qd is not None:
            self.qd.setflags(write=False)


@dataclasses.dataclass(frozen=True, slots=True)
class LinkQuality:
    """The link over the last ``QUALITY_WINDOW`` second."""

    rate_hz: float
    """Accepted states per second."""
    loss_pct: float
    """Frames sent (older than the state timeout) that got no accepted reply [%]."""
    latency_ms: float
    """Mean round trip, host send → accepted reply [ms] (nan: none measured)."""
    latency_p99_ms: float
    jitter_ms: float
    """Mean |difference| of successive round trips [ms] (RFC 3550 style)."""
    sent: int
    accepted: int


class HardwareLink:
    """The exoskeleton behind UDP, as a ``Plant``.

    Args:
        host: Device address.
        port: Device UDP port.
        rate_hz: Control rate [Hz]; ``period`` = 1 / rate_hz.
        timeout: How long ``apply``/``heartbeat`` wait for the reply [s] (None: one period).
        connect_timeout: How long the constructor waits for the device's first state [s].

    Attributes ``enable`` (torque wanted; the owner clears it to disarm) and ``stop`` (stop
    request, sent with every frame while set) shape the frames ``apply`` sends.
    """

    is_simulated = False

    def __init__(
        self,
        host: str,
        port: int,
        rate_hz: float = 1000.0,
        timeout: float | None = None,
        connect_timeout: float = 1.0,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive rate [Hz], got {rate_hz!r}")
        self.period = 1.0 / rate_hz
        self.reply_timeout = self.period if timeout is None else float(timeout)
        self.state_timeout = hp.host_state_timeout(self.period)
        self.idle_timeout = hp.host_state_timeout(hp.HEARTBEAT_INTERVAL)
        self.enable = True
        self.stop = False
        self.counters: Counter[str] = Counter()
        self.last_valid_time: float | None = None
        """Host monotonic time of the last accepted state [s] (None: none yet)."""
        self._closed = False
        self._seq = 0
        self._index = 0  # frames sent (host-side count, for matching replies)
        self._last: LinkState | None = None
        self._last_seq: int | None = None
        self._last_dev_us: int | None = None
        self._offset: int | None = None  # device seq − host frame index, set at each baseline
        self._sends: deque[list] = deque()  # [time, index, answered], consecutive indices, bounded by time
        self._accepts: deque[float] = deque()
        self._lat: deque[tuple[float, float]] = deque()
        info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
        self.device = info[0][4][:2]
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1" if self.device[0].startswith("127.") else "0.0.0.0", 0))
        self._sock.setblocking(False)
        deadline = time.monotonic() + connect_timeout
        while self._last is None:
            self.heartbeat()
            if self._last is None and time.monotonic() > deadline:
                self._sock.close()
                self._closed = True
                raise LinkError(f"no state frame from udp://{host}:{port} within {connect_timeout} s")
            if self._last is None:
                self._poll(min(hp.HEARTBEAT_INTERVAL, max(0.0, deadline - time.monotonic())))

    # -- Plant --------------------------------------------------------------------------------

    def reset(self, q: np.ndarray) -> None:
        raise LinkError("a hardware leg cannot be reset to a pose: move it there (HardwareLink.reset refuses)")

    def read(self) -> LinkState:
        """The latest accepted state (after taking in whatever has arrived, without waiting)."""
        if not self._closed:
            self._poll(0.0)
        assert self._last is not None  # the constructor got one
        return self._last

    def apply(self, tau: np.ndarray) -> None:
        """Send ``tau`` [N·m] (enable unless disarmed), then wait up to ``timeout`` for the reply."""
        if self._closed:
            raise RuntimeError("the hardware link is closed")
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (2,) or not np.all(np.isfinite(tau)):
            raise ValueError(f"tau must be 2 finite torques [N·m], got {tau!r}")
        frame = hp.CommandFrame(
            self._seq, time.monotonic_ns() // 1000, (float(tau[0]), float(tau[1])),
            enable=self.enable and not self.stop, stop=self.stop,
        )  # fmt: skip
        self._exchange(frame)

    def heartbeat(self) -> bool:
        """Send a heartbeat (the idle keep-alive, every ``HEARTBEAT_INTERVAL``); True if a fresh state came."""
        if self._closed:
            raise RuntimeError("the hardware link is closed")
        return self._exchange(hp.heartbeat_frame(self._seq, time.monotonic_ns() // 1000, stop=self.stop))

    def close(self) -> None:
        """Command zero torque with enable low, then close the socket (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            frame = hp.CommandFrame(self._seq, time.monotonic_ns() // 1000, (0.0, 0.0), enable=False, stop=self.stop)
            self._sock.sendto(hp.encode_command(frame), self.device)
        except OSError:
            self.counters["send_error"] += 1
        finally:
            self._sock.close()

    def __enter__(self) -> HardwareLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- link ---------------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    def stale(self, now: float | None = None, idle: bool = False) -> bool:
        """No valid state for longer than ``host_state_timeout`` (of the period, or of the heartbeat interval when idle)."""
        if self.last_valid_time is None:
            return True
        now = time.monotonic() if now is None else now
        return now - self.last_valid_time > (self.idle_timeout if idle else self.state_timeout)

    def rebaseline(self) -> None:
        """Take the next frame as the new baseline of the seq and timestamp checks (after an operator's reset)."""
        self._last_seq = self._last_dev_us = self._offset = None

    def quality(self, now: float | None = None) -> LinkQuality:
        now = time.monotonic() if now is None else now
        self._trim(now)
        lo = now - QUALITY_WINDOW
        accepted = sum(1 for t in self._accepts if t >= lo)
        due = [ok for t, _, ok in self._sends if lo <= t <= now - self.state_timeout]
        sent = sum(1 for t, _, _ in self._sends if t >= lo)
        loss = 100.0 * due.count(False) / len(due) if due else 0.0
        lat = np.array([x for t, x in self._lat if t >= lo])
        if lat.size:
            mean, p99 = float(lat.mean()) * 1e3, float(np.percentile(lat, 99)) * 1e3
            jitter = float(np.mean(np.abs(np.diff(lat)))) * 1e3 if lat.size > 1 else 0.0
        else:
            mean = p99 = jitter = math.nan
        return LinkQuality(accepted / QUALITY_WINDOW, loss, mean, p99, jitter, sent, accepted)

    # -- internals ----------------------------------------------------------------------------

    def _exchange(self, frame: hp.CommandFrame) -> bool:
        before = self._last
        sent_at = time.monotonic()
        try:
            self._sock.sendto(hp.encode_command(frame), self.device)
            self.counters["sent"] += 1
        except OSError:
            self.counters["send_error"] += 1
        self._sends.append([sent_at, self._index, False])
        self._index += 1
        self._seq = hp.seq_next(self._seq)
        deadline = sent_at + self.reply_timeout
        while self._last is before:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.counters["reply_timeout"] += 1
                break
            self._poll(remaining)
        self._trim(time.monotonic())
        return self._last is not before

    def _poll(self, timeout: float) -> None:
        """Take in every datagram waiting; wait up to ``timeout`` [s] for the first one."""
        try:
            ready, _, _ = select.select([self._sock], [], [], max(0.0, timeout))
        except (OSError, ValueError):
            return
        if not ready:
            return
        for _ in range(256):  # bounded: a flood cannot hold the loop
            try:
                data, addr = self._sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.counters["recv_error"] += 1
                return
            self._take(data, addr, time.monotonic())

    def _take(self, data: bytes, addr: tuple, now: float) -> None:
        if tuple(addr[:2]) != tuple(self.device):
            self.counters["foreign"] += 1
            return
        try:
            f = hp.decode_state(data)
        except hp.ProtocolError as exc:
            self.counters[exc.reason] += 1
            return
        if self._last_seq is not None:
            if f.seq == self._last_seq:
                self.counters["duplicate"] += 1
                return
            if not hp.seq_newer(f.seq, self._last_seq):
                self.counters["out_of_order"] += 1
                return
            if f.device_time_us <= self._last_dev_us:  # type: ignore[operator]
                self.counters["old_timestamp"] += 1
                return
            gap = (f.seq - self._last_seq) % hp.SEQ_MODULUS - 1
            if gap:
                self.counters["seq_gap"] += gap  # device frames that never arrived (lost or rejected)
        else:
            self._offset = (f.seq - (self._index - 1)) % hp.SEQ_MODULUS
        self._last_seq, self._last_dev_us = f.seq, f.device_time_us
        self.counters["accepted"] += 1
        self.last_valid_time = now
        self._accepts.append(now)
        self._match(f.seq, now)
        self._last = LinkState(
            t=f.device_time_us * 1e-6, q=np.array(f.q), tau_measured=np.array(f.tau_measured),
            qd=np.array(f.qd), seq=f.seq, device_time_us=f.device_time_us, status=f.status, faults=f.faults,
            received_at=now,
        )  # fmt: skip

    def _match(self, seq: int, now: float) -> None:
        """The host frame this state answers (the device replies once per accepted frame, in order)."""
        index = (seq - self._offset) % hp.SEQ_MODULUS  # type: ignore[operator]
        if index >= self._index:  # more replies than frames: the mapping slipped, take this as the baseline
            self._offset = (seq - (self._index - 1)) % hp.SEQ_MODULUS
            index = self._index - 1
        if not self._sends:
            return
        i = index - self._sends[0][1]  # indices are consecutive: O(1)
        if 0 <= i < len(self._sends):
            entry = self._sends[i]
            if not entry[2]:
                entry[2] = True
                self._lat.append((now, now - entry[0]))

    def _trim(self, now: float) -> None:
        lo = now - QUALITY_WINDOW - 2 * self.idle_timeout
        while self._accepts and self._accepts[0] < lo:
            self._accepts.popleft()
        while self._lat and self._lat[0][0] < lo:
            self._lat.popleft()
        while self._sends and self._sends[0][0] < lo:
            self._sends.popleft()
