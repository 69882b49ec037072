"""The host side of the UDP link to the exoskeleton (protocol v3): a ``Plant`` over ``hardware_protocol``.

``HardwareLink(host, port)`` opens a session in its constructor: it sends a HELLO with a fresh
random session id and its rate, takes the device's CONFIG (``device_config``: mode, rate, channel
mapping, limits) and refuses a device of another protocol version or rate (``LinkError``). Every
accepted state is mapped to the FORMULATION convention (hip first) through the config, and every
torque command back to the device's channels.

- **Lockstep** device: ``apply`` sends one command and waits (bounded: ``timeout``, one period by
  default) for the state that echoes it, so the loop gets a fresh state each tick.
- **Free-running** device: ``apply`` sends and returns; ``read`` takes whatever has arrived.

Every received datagram is checked (docs/hardware-protocol.md, "What each side rejects"):
decoder reasons, foreign sender, another session, duplicate or out-of-order seq, old device
timestamp. Rejections are counted in ``counters`` by reason; nothing a datagram holds makes
``read`` or ``apply`` raise. NaN in an accepted state is passed through: the supervisor faults
on it. Staleness is a pure function of the host clock: ``stale(now)`` is ``now − last_valid_time
> host_state_timeout(period)`` = max(3 periods, 10 ms).
"""

from __future__ import annotations

import dataclasses
import math
import select
import socket
import time
from collections import Counter

import numpy as np

from exoffc_core.errors import ExoffcError
from exoffc_core.gaps import GapRecord
from exoffc_core.hardware import device_config as dc
from exoffc_core.hardware import protocol as hp
from exoffc_core.hardware.link_quality import QUALITY_WINDOW, LinkQuality, QualityMeter
from exoffc_core.plant import PlantCapabilities, PlantState

__all__ = ["QUALITY_WINDOW", "HardwareLink", "LinkError", "LinkQuality", "LinkState"]

HELLO_RETRY = 0.020
"""[s] the hello is sent again this often until a CONFIG comes."""


class LinkError(ExoffcError, ConnectionError):
    """The device did not answer when the link opened, or does not match the host (version, rate)."""


@dataclasses.dataclass(frozen=True, slots=True)
class LinkState(PlantState):
    """A ``PlantState`` from the device, mapped to the FORMULATION convention, with the link's fields.

    ``qd`` is the device's joint rates; ``device_stop`` (stop button or emergency stop) and
    ``device_fault`` (any fault bit, FAULT_COMMAND_TIMEOUT included) come from its status and fault bits.
    """

    seq: int = 0
    device_time_us: int = 0
    echo_seq: int = 0
    """The seq of the last command the device had accepted (0: none yet)."""
    status: int = 0
    faults: int = 0
    received_at: float = 0.0
    """Host monotonic time the frame was accepted [s]."""


def device_stop(status: int, faults: int) -> bool:
    """The device's stop button is pressed or its emergency stop has cut power."""
    return bool(status & hp.STATUS_STOP_BUTTON or faults & hp.FAULT_ESTOP)


class HardwareLink:
    """The exoskeleton behind UDP, as a ``Plant``.

    Args:
        host: Device address.
        port: Device UDP port.
        rate_hz: Control rate [Hz]; ``period`` = 1 / rate_hz. The device's must be the same.
        timeout: Lockstep: how long ``apply``/``heartbeat`` wait for the reply [s] (None: one period).
        connect_timeout: How long the constructor waits for the CONFIG and the first state [s].

    Attributes ``enable`` (torque wanted; the owner clears it to disarm) and ``stop`` (stop
    request, sent with every frame while set) shape the frames ``apply`` sends.
    """

    def __init__(
        self,
        host: str,
        port: int,
        rate_hz: float = 1000.0,
        timeout: float | None = None,
        connect_timeout: float = 1.0,
    ) -> None:
        if isinstance(rate_hz, bool) or not (
            isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0
        ):
            raise ValueError(f"rate_hz must be a positive rate [Hz], got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / rate_hz
        self.reply_timeout = self.period if timeout is None else float(timeout)
        self.state_timeout = hp.host_state_timeout(self.period)
        self.idle_timeout = hp.host_state_timeout(hp.HEARTBEAT_INTERVAL)
        self.gaps = GapRecord(self.state_timeout)
        """Gaps between accepted states longer than the watchdog time (``state_timeout``), on the host's clock,
        while the host was looking (a gap the host was away for is not the device's)."""
        self._looked: float | None = None
        self.enable = True
        self.stop = False
        self.counters: Counter[str] = Counter()
        self.last_valid_time: float | None = None
        """Host monotonic time of the last accepted state [s] (None: none yet)."""
        self.session_id = dc.new_session_id()
        self.address = f"{host}:{port}"
        self._closed = False
        self._seq = 0
        self._last: LinkState | None = None
        self._last_seq: int | None = None
        self._last_dev_us: int | None = None
        self._last_echo: int | None = None
        info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
        self.device: tuple[str, int] = (str(info[0][4][0]), int(info[0][4][1]))
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1" if self.device[0].startswith("127.") else "0.0.0.0", 0))
        self._sock.setblocking(False)
        try:
            deadline = time.monotonic() + connect_timeout
            self.device_config: dc.DeviceConfig = self._open_session(deadline)
            self.lockstep = self.device_config.lockstep
            self._meter = QualityMeter(self.lockstep, self.state_timeout)
            while self._last is None:
                self.heartbeat()
                if self._last is None and time.monotonic() > deadline:
                    raise LinkError(f"the device at udp://{self.address} sent its CONFIG but no state frame "
                                    f"within {connect_timeout} s")  # fmt: skip
                if self._last is None:
                    self._poll(min(hp.HEARTBEAT_INTERVAL, max(0.0, deadline - time.monotonic())))
        except BaseException:
            self._sock.close()
            self._closed = True
            raise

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
        """Send ``tau`` (FORMULATION, hip first) [N·m], enabled unless disarmed; lockstep: wait for the reply."""
        if self._closed:
            raise RuntimeError("the hardware link is closed")
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (2,) or not np.all(np.isfinite(tau)):
            raise ValueError(f"tau must be 2 finite torques [N·m], got {tau!r}")
        frame = hp.CommandFrame(
            self.session_id, self._seq, _now_us(), self.device_config.to_device(tau, offset=False),
            enable=self.enable and not self.stop, stop=self.stop,
        )  # fmt: skip
        self._exchange(frame)

    def heartbeat(self) -> bool:
        """Send a heartbeat (the idle keep-alive, every ``HEARTBEAT_INTERVAL``); True if a fresh state came."""
        if self._closed:
            raise RuntimeError("the hardware link is closed")
        return self._exchange(hp.heartbeat_frame(self.session_id, self._seq, _now_us(), stop=self.stop))

    def close(self) -> None:
        """Command zero torque with enable low, then close the socket (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            frame = hp.CommandFrame(self.session_id, self._seq, _now_us(), (0.0, 0.0), enable=False, stop=self.stop)
            self._sock.sendto(hp.encode_command(frame), self.device)
        except OSError:
            self.counters["send_error"] += 1
        finally:
            self._sock.close()

    def __enter__(self) -> HardwareLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def capabilities(self) -> PlantCapabilities:
        return PlantCapabilities(
            simulated_patient=False, ticks_are_time=self.lockstep, device=True, state_gap=self.device_config.state_gap
        )

    @property
    def pushing(self) -> bool:
        return False

    def true_parameters(self) -> None:
        return None  # a patient's leg: only the adaptation's estimate â is known

    def describe_patient(self) -> None:
        return None

    # -- link ---------------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def calibrated(self) -> bool:
        """The latest state says the encoders are referenced (STATUS_CALIBRATED)."""
        return self._last is not None and bool(self._last.status & hp.STATUS_CALIBRATED)

    def check_limits(self, q_min, q_max, torque_limit) -> str:
        """Empty when the host's limits (FORMULATION, hip first, [rad], [N·m]) lie inside the device's; else why not.

        (``DeviceConfig.check_limits``.)
        """
        return self.device_config.check_limits(q_min, q_max, torque_limit)

    def stale(self, now: float | None = None, idle: bool = False) -> bool:
        """No valid state for longer than ``host_state_timeout`` (of the period; idle: of the heartbeat interval)."""
        if self.last_valid_time is None:
            return True
        now = time.monotonic() if now is None else now
        return now - self.last_valid_time > (self.idle_timeout if idle else self.state_timeout)

    def rebaseline(self) -> None:
        """Take the next frame as the new baseline of the seq and timestamp checks (after an operator's reset)."""
        self._last_seq = self._last_dev_us = None

    def quality(self, now: float | None = None) -> LinkQuality:
        """The link over the last ``QUALITY_WINDOW`` second before ``now`` (host monotonic [s])."""
        return self._meter.quality(time.monotonic() if now is None else now)

    def link_status(self, now: float | None = None) -> dict:
        """What a dashboard shows, JSON-friendly (NaN → None). Device limits are FORMULATION, hip first."""
        now = time.monotonic() if now is None else now
        q, cfg, st = self.quality(now), self.device_config, self._last
        q_min, q_max, torque_limit = cfg.formulation_limits()
        return {
            "address": self.address,
            "mode": cfg.mode,
            "session_id": self.session_id,
            "stale": self.stale(now),
            "age_ms": None if self.last_valid_time is None else _json((now - self.last_valid_time) * 1e3),
            "quality": {k: _json(v) if isinstance(v, float) else v for k, v in dataclasses.asdict(q).items()},
            "counters": dict(self.counters),
            "gaps": self.gaps.summary(now),
            "device": {
                "rate_hz": cfg.rate_hz,
                "joint_order": list(cfg.joint_order),
                "signs": list(cfg.signs),
                "offsets_deg": [math.degrees(x) for x in cfg.offsets],
                "q_min_deg": [math.degrees(x) for x in q_min],
                "q_max_deg": [math.degrees(x) for x in q_max],
                "torque_limit_Nm": list(torque_limit),
                "state_gap_ms": cfg.state_gap * 1e3,
                "command_timeout_ms": cfg.command_timeout * 1e3,
            },
            "status_bits": hp.bit_names(st.status, hp.STATUS_NAMES) if st else [],
            "fault_bits": hp.bit_names(st.faults, hp.FAULT_NAMES) if st else [],
        }

    # -- internals ----------------------------------------------------------------------------

    def _open_session(self, deadline: float) -> dc.DeviceConfig:
        hello = dc.encode_hello(dc.HelloFrame(self.session_id, _now_us(), self.rate_hz))
        versions: set[int] = set()
        next_send = 0.0
        while True:
            now = time.monotonic()
            if now > deadline:
                if versions:
                    raise LinkError(
                        f"the device at udp://{self.address} speaks protocol version {sorted(versions)}, exoffc speaks "
                        f"{hp.VERSION}: update the firmware or exoffc so that they match"
                    )
                raise LinkError(f"no CONFIG from udp://{self.address} in answer to a HELLO: is the device (or "
                                f"exoffc emulate) running there, protocol v{hp.VERSION}?")  # fmt: skip
            if now >= next_send:
                try:
                    self._sock.sendto(hello, self.device)
                    self.counters["hello"] += 1
                except OSError:
                    self.counters["send_error"] += 1
                next_send = now + HELLO_RETRY
            for data, addr in self._receive(min(next_send, deadline) - now):
                if tuple(addr[:2]) != tuple(self.device):
                    self.counters["foreign"] += 1
                    continue
                try:
                    cfg = dc.decode_config(data)
                except hp.ProtocolError as exc:
                    if exc.reason == "version" and len(data) >= 5:
                        versions.add(data[4])
                    self.counters["before_config"] += 1  # e.g. a state frame of a session ending
                    continue
                if cfg.session_id != self.session_id:
                    self.counters["session"] += 1
                    continue
                if abs(cfg.rate_hz - self.rate_hz) > 1e-9 * self.rate_hz:
                    raise LinkError(
                        f"the device at udp://{self.address} runs at {cfg.rate_hz:g} Hz, the host at {self.rate_hz:g} "
                        f"Hz: start both at the same rate (exoffc emulate --rate {self.rate_hz:g})"
                    )
                return cfg

    def _exchange(self, frame: hp.CommandFrame) -> bool:
        before = self._last
        sent_at = time.monotonic()
        try:
            self._sock.sendto(hp.encode_command(frame), self.device)
            self.counters["sent"] += 1
        except OSError:
            self.counters["send_error"] += 1
        self._meter.sent(sent_at, frame.seq)
        self._seq = hp.seq_next(self._seq)
        if not self.lockstep:
            self._poll(0.0)
            return self._last is not before
        deadline = sent_at + self.reply_timeout
        while self._last_echo != frame.seq:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.counters["reply_timeout"] += 1
                break
            self._poll(remaining)
        return self._last is not before

    def _receive(self, timeout: float):
        """The datagrams waiting, after waiting up to ``timeout`` [s] for the first one (at most 256)."""
        try:
            ready, _, _ = select.select([self._sock], [], [], max(0.0, timeout))
        except (OSError, ValueError):
            return
        if not ready:
            return
        for _ in range(256):  # bounded: a flood cannot hold the loop
            try:
                yield self._sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable: the device is gone
                self.counters["recv_error"] += 1
                return

    def _poll(self, timeout: float) -> None:
        # A host that did not look for longer than the watchdog time (a loop that stalled, or had not started)
        # finds states that waited in the socket: that gap is the host's, not the device's stream's.
        start = time.monotonic()
        away = self._looked is not None and start - self._looked > self.state_timeout
        for data, addr in self._receive(timeout):
            self._take(data, addr, time.monotonic(), away)
        self._looked = time.monotonic()

    def _take(self, data: bytes, addr: tuple, now: float, host_away: bool = False) -> None:
        if tuple(addr[:2]) != tuple(self.device):
            self.counters["foreign"] += 1
            return
        if bytes(data[:4]) == hp.CONFIG_MAGIC:  # the answer to a repeated hello: not a bad state frame
            self.counters["config_repeat"] += 1
            return
        try:
            f = hp.decode_state(data)
        except hp.ProtocolError as exc:
            self.counters[exc.reason] += 1
            return
        reason = hp.reject_reason(
            f.session_id, f.seq, f.device_time_us, self.session_id, self._last_seq, self._last_dev_us
        )
        if reason is not None:
            self.counters[reason] += 1
            return
        gap = 0
        if self._last_seq is not None:
            gap = (f.seq - self._last_seq) % hp.SEQ_MODULUS - 1
            if gap:
                self.counters["seq_gap"] += gap  # device frames that never arrived (lost or rejected)
        self._last_seq, self._last_dev_us = f.seq, f.device_time_us
        self.counters["accepted"] += 1
        self.last_valid_time = now
        if host_away:
            self.gaps.restart(now)
        else:
            self.gaps.event(now)
        self._meter.accepted(now, gap)
        if f.echo_host_time_us and (self._last_echo is None or hp.seq_newer(f.echo_seq, self._last_echo)):
            self._meter.echoed(now, f.echo_seq, now - f.echo_host_time_us * 1e-6)
            self._last_echo = f.echo_seq
        cfg = self.device_config
        self._last = LinkState(
            t=f.device_time_us * 1e-6, q=np.array(cfg.to_formulation(f.q)),
            tau_measured=np.array(cfg.to_formulation(f.tau_measured, offset=False)),
            qd=np.array(cfg.to_formulation(f.qd, offset=False)), seq=f.seq, device_time_us=f.device_time_us,
            echo_seq=f.echo_seq, status=f.status, faults=f.faults, received_at=now,
            device_stop=device_stop(f.status, f.faults), device_fault=f.faults != 0,
        )  # fmt: skip
        self._meter.trim(now)


def _now_us() -> int:
    """Host monotonic clock [µs], the clock of ``time.monotonic`` (so echoed timestamps compare with it)."""
    return time.monotonic_ns() // 1000


def _json(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)
