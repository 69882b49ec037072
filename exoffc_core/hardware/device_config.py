"""The session handshake of the wire protocol (version 3): HELLO (host → device) and CONFIG (device → host).

docs/hardware-protocol.md, "Opening a session", is the firmware author's description; this module
is its executable form, re-exported by ``hardware_protocol``. The host sends a ``HelloFrame`` with
a fresh random session id and its control rate; the device adopts the id and answers with its
CONFIG (``DeviceConfig``): its mode, rate, how its channels map to the FORMULATION convention and
its limits, and how late its states may come and how long its own watchdog waits for the host.

The mapping, per device channel c carrying joint j (``joint_order[c]``)::

    q_formulation[j]   = sign[c] · q_device[c] + offset[c]        [rad]
    q̇_formulation[j]  = sign[c] · q̇_device[c]                    [rad/s]
    tau_formulation[j] = sign[c] · tau_device[c]                  [N·m] (and tau_device[c] = sign[c] · tau[j])

Limits travel in the **device frame, by device channel**, as the firmware knows them;
``DeviceConfig.formulation_limits`` converts them (a sign of −1 swaps a range's ends).
"""

from __future__ import annotations

import dataclasses
import math
import secrets
import struct
from collections.abc import Sequence
from typing import Final

import numpy as np

from exoffc_core.hardware import protocol as hp
from exoffc_core.hardware.codec import ProtocolError, check_pair, check_session, check_uint, crc, envelope

HELLO_FORMAT: Final = "<4sBBHIIQdI"
"""magic, version, kind, reserved, session_id, reserved, host_time_us, rate_hz, crc."""
CONFIG_FORMAT: Final = "<4sBBBBIBBbbQd8dIII"
"""magic, version, kind, mode, reserved, session_id, joint[2], sign[2], device_time_us, rate_hz,
offset[2], q_min[2], q_max[2], torque_limit[2], state_gap_us, command_timeout_us, crc."""
HELLO_SIZE: Final = struct.calcsize(HELLO_FORMAT)
CONFIG_SIZE: Final = struct.calcsize(CONFIG_FORMAT)
_HELLO_BODY = struct.Struct(HELLO_FORMAT[:-1])
_CONFIG_BODY = struct.Struct(CONFIG_FORMAT[:-1])

LINK_MODES: Final = ("lockstep", "free-running")
"""Device control modes, by their wire value (CONFIG byte 6)."""
JOINTS: Final = ("hip", "knee")
"""FORMULATION joints, by their wire value (CONFIG bytes 12-13): q1 hip, q2 knee."""
STATE_GAP_MAX: Final = 0.5
"""[s] the longest ``state_gap`` a device may declare (a longer silence is a lost link, whatever it says)."""
COMMAND_TIMEOUT_RANGE: Final = (2 * hp.HEARTBEAT_INTERVAL, 1.0)
"""[s] the device watchdog times a host accepts: at least two heartbeat intervals (an idle host feeds it every
``HEARTBEAT_INTERVAL``), at most 1 s."""
LIMIT_TOLERANCE: Final = 1e-9
"""[rad] or [N·m]: slack of ``check_limits`` for limits that went through degrees and the mapping."""


def new_session_id() -> int:
    """A fresh random, non-zero uint32 session id (the host picks one per link it opens)."""
    return secrets.randbelow(hp.SEQ_MODULUS - 1) + 1


def _rate(value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ProtocolError("value", f"rate_hz must be a finite rate > 0 [Hz], got {value!r}")
    return float(value)


def _floats(name: str, value: object, *, positive: bool = False) -> tuple[float, float]:
    pair = check_pair(name, value, finite=True)
    if positive and not all(x > 0 for x in pair):
        raise ProtocolError("value", f"{name} must be > 0, got {pair}")
    return pair


def _seconds(name: str, value: object, lo: float, hi: float) -> float:
    """A time in [lo, hi] [s], rounded to the whole µs it travels as."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProtocolError("value", f"{name} must be a time in [{lo:g}, {hi:g}] s, got {value!r}")
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ProtocolError("value", f"{name} must be a time in [{lo:g}, {hi:g}] s, got {value!r}")
    return round(float(value) * 1e6) / 1e6


@dataclasses.dataclass(frozen=True, slots=True)
class HelloFrame:
    """The host opens (or reopens) a session (host → device)."""

    session_id: int
    """A fresh random non-zero uint32 (``new_session_id``); every later frame of the session carries it."""
    host_time_us: int
    """Host monotonic clock when sent [µs]."""
    rate_hz: float
    """The host's control rate [Hz]; the device's must equal it."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "session_id", check_session(self.session_id))
        object.__setattr__(self, "host_time_us", check_uint("host_time_us [µs]", self.host_time_us, 64))
        object.__setattr__(self, "rate_hz", _rate(self.rate_hz))


@dataclasses.dataclass(frozen=True, slots=True)
class DeviceConfig:
    """The device's CONFIG: its mode, rate, channel mapping and limits. Everything per device channel.

    Limits are in the device frame (what its firmware checks); ``formulation_limits`` gives them in
    the FORMULATION convention, hip first.
    """

    session_id: int
    """The session the device adopted (the hello's)."""
    mode: str
    """``"lockstep"`` (one state per accepted command, the leg advances one period per command) or
    ``"free-running"`` (one state per device tick at ``rate_hz``, commands update the held torque)."""
    rate_hz: float
    """Device control rate [Hz]."""
    joint_order: tuple[str, str] = ("hip", "knee")
    """The FORMULATION joint each device channel carries: channel 0, channel 1."""
    signs: tuple[int, int] = (1, 1)
    """+1 or −1 per channel: q_formulation = sign · q_device + offset."""
    offsets: tuple[float, float] = (0.0, 0.0)
    """[rad] per channel, added after the sign."""
    q_min: tuple[float, float] = (math.radians(90.0), 0.0)
    """Lower end of each channel's range, device frame [rad]."""
    q_max: tuple[float, float] = (math.radians(270.0), math.radians(120.0))
    """Upper end of each channel's range, device frame [rad]."""
    torque_limit: tuple[float, float] = (100.0, 100.0)
    """The most each channel's drive may be asked for, |tau| [N·m]."""
    device_time_us: int = 0
    """Device clock when the CONFIG was sent [µs]."""
    state_gap: float = 0.0
    """[s] the longest gap between its state frames the device declares in normal running (0 to
    ``STATE_GAP_MAX``, whole µs on the wire). The host zeroes the torque after its watchdog time (10 ms at
    1 kHz) without a state, and latches a lost link only after max(watchdog time, this). A device on a
    real-time controller declares 0 (never later than the watchdog time); one on a desktop declares what its
    scheduler allows (``exoffc emulate``: 0.1 s)."""
    command_timeout: float = hp.DEVICE_COMMAND_TIMEOUT
    """[s] the device's own watchdog T_dev: no valid command or heartbeat for this long → zero torque and
    FAULT_COMMAND_TIMEOUT latched (``COMMAND_TIMEOUT_RANGE``, whole µs on the wire)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "session_id", check_session(self.session_id))
        if self.mode not in LINK_MODES:
            raise ProtocolError("value", f"mode must be one of {LINK_MODES}, got {self.mode!r}")
        object.__setattr__(self, "rate_hz", _rate(self.rate_hz))
        order = tuple(self.joint_order) if isinstance(self.joint_order, (tuple, list)) else ()
        if sorted(order) != sorted(JOINTS):
            raise ProtocolError("value", f"joint_order must name each of {JOINTS} once, got {self.joint_order!r}")
        object.__setattr__(self, "joint_order", order)
        signs = tuple(self.signs) if isinstance(self.signs, (tuple, list)) else ()
        if len(signs) != 2 or any(isinstance(s, bool) or s not in (1, -1) for s in signs):
            raise ProtocolError("value", f"signs must be two of +1, -1, got {self.signs!r}")
        object.__setattr__(self, "signs", tuple(int(s) for s in signs))
        object.__setattr__(self, "offsets", _floats("offsets [rad]", self.offsets))
        object.__setattr__(self, "q_min", _floats("q_min [rad]", self.q_min))
        object.__setattr__(self, "q_max", _floats("q_max [rad]", self.q_max))
        object.__setattr__(self, "torque_limit", _floats("torque_limit [N·m]", self.torque_limit, positive=True))
        if not all(lo < hi for lo, hi in zip(self.q_min, self.q_max)):
            raise ProtocolError("value", f"q_min must be below q_max per channel, got {self.q_min} and {self.q_max}")
        object.__setattr__(self, "device_time_us", check_uint("device_time_us [µs]", self.device_time_us, 64))
        object.__setattr__(self, "state_gap", _seconds("state_gap", self.state_gap, 0.0, STATE_GAP_MAX))
        lo, hi = COMMAND_TIMEOUT_RANGE
        object.__setattr__(self, "command_timeout", _seconds("command_timeout", self.command_timeout, lo, hi))

    @classmethod
    def from_formulation(
        cls,
        session_id: int,
        mode: str,
        rate_hz: float,
        q_min: Sequence[float],
        q_max: Sequence[float],
        torque_limit: Sequence[float],
        joint_order: Sequence[str] = JOINTS,
        signs: Sequence[int] = (1, 1),
        offsets: Sequence[float] = (0.0, 0.0),
        device_time_us: int = 0,
        state_gap: float = 0.0,
        command_timeout: float = hp.DEVICE_COMMAND_TIMEOUT,
    ) -> DeviceConfig:
        """A config whose limits are given in the FORMULATION convention (hip first) [rad, N·m]."""
        if sorted(joint_order) != sorted(JOINTS) or len(signs) != 2 or len(offsets) != 2:
            raise ProtocolError("value", f"joint_order must name each of {JOINTS} once, with two signs and offsets, "
                                f"got {joint_order!r}, {signs!r}, {offsets!r}")  # fmt: skip
        lo, hi, tl = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        for c, joint in enumerate(joint_order):
            j, s, o = JOINTS.index(joint), signs[c], offsets[c]
            a, b = (q_min[j] - o) * s, (q_max[j] - o) * s
            lo[c], hi[c], tl[c] = min(a, b), max(a, b), torque_limit[j]
        return cls(session_id, mode, rate_hz, tuple(joint_order), tuple(signs), tuple(offsets),  # type: ignore[arg-type]  # the tuples of two are checked in __post_init__
                   tuple(lo), tuple(hi), tuple(tl), device_time_us, state_gap, command_timeout)  # type: ignore[arg-type]  # fmt: skip

    @property
    def lockstep(self) -> bool:
        return self.mode == "lockstep"

    @property
    def channels(self) -> tuple[int, int]:
        """The device channel of each FORMULATION joint: (hip's, knee's)."""
        return self.joint_order.index("hip"), self.joint_order.index("knee")

    def to_formulation(self, x: Sequence[float], offset: bool = True) -> tuple[float, float]:
        """Device-channel values (q with ``offset``; q̇ and torque without) → FORMULATION, hip first."""
        out = []
        for c in self.channels:
            v = self.signs[c] * x[c]
            out.append(v + self.offsets[c] if offset else v)
        return out[0], out[1]

    def to_device(self, x: Sequence[float] | np.ndarray, offset: bool = True) -> tuple[float, float]:
        """FORMULATION values, hip first → device channels (the inverse of ``to_formulation``)."""
        out = [0.0, 0.0]
        for j, c in enumerate(self.channels):
            out[c] = self.signs[c] * ((x[j] - self.offsets[c]) if offset else x[j])
        return out[0], out[1]

    def formulation_limits(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """(q_min, q_max, torque_limit) in the FORMULATION convention, hip first [rad, rad, N·m]."""
        lo, hi, tl = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        for j, c in enumerate(self.channels):
            s, o = self.signs[c], self.offsets[c]
            a, b = s * self.q_min[c] + o, s * self.q_max[c] + o
            lo[j], hi[j], tl[j] = min(a, b), max(a, b), self.torque_limit[c]
        return (lo[0], lo[1]), (hi[0], hi[1]), (tl[0], tl[1])

    def check_limits(self, q_min: Sequence[float], q_max: Sequence[float], torque_limit: Sequence[float]) -> str:
        """Empty when the host's limits (FORMULATION, hip first, [rad], [N·m]) lie inside the device's; else why not."""
        d_lo, d_hi, d_tl = self.formulation_limits()
        tol = LIMIT_TOLERANCE
        for j, joint in enumerate(JOINTS):
            lo, hi, tl = float(q_min[j]), float(q_max[j]), float(torque_limit[j])
            if not all(math.isfinite(v) for v in (lo, hi, tl)):
                return f"{joint}: the host's limits must be finite, got range ({lo}, {hi}) rad, torque {tl} N·m"
            if lo < d_lo[j] - tol or hi > d_hi[j] + tol:
                return (f"{joint}: the host's range {math.degrees(lo):.1f}..{math.degrees(hi):.1f} deg reaches outside "
                        f"the device's {math.degrees(d_lo[j]):.1f}..{math.degrees(d_hi[j]):.1f} deg")  # fmt: skip
            if abs(tl) > d_tl[j] + tol:
                return f"{joint}: the host's torque limit {abs(tl):.1f} N·m exceeds the device's {d_tl[j]:.1f} N·m"
        return ""


def encode_hello(frame: HelloFrame) -> bytes:
    """The ``HELLO_SIZE`` bytes of ``frame``."""
    if not isinstance(frame, HelloFrame):
        raise ProtocolError("value", f"encode_hello takes a HelloFrame, got {type(frame).__name__}")
    body = _HELLO_BODY.pack(
        hp.HELLO_MAGIC, hp.VERSION, hp.KIND_HELLO, 0, frame.session_id, 0, frame.host_time_us, frame.rate_hz
    )
    return body + crc(body)


def decode_hello(data: bytes | bytearray | memoryview) -> HelloFrame:
    """The hello in ``data``; ``ProtocolError`` (and nothing else) for any other input."""
    buf = envelope(data, HELLO_SIZE, hp.HELLO_MAGIC, "hello")
    _, _, kind, reserved1, session, reserved2, t_us, rate = _HELLO_BODY.unpack_from(buf)
    if kind != hp.KIND_HELLO:
        raise ProtocolError("value", f"a hello frame has kind {hp.KIND_HELLO}, got {kind}")
    if reserved1 or reserved2:
        raise ProtocolError("value", "reserved bytes 6-7 and 12-15 must be zero")
    return HelloFrame(session, t_us, rate)


def encode_config(config: DeviceConfig) -> bytes:
    """The ``CONFIG_SIZE`` bytes of ``config``."""
    if not isinstance(config, DeviceConfig):
        raise ProtocolError("value", f"encode_config takes a DeviceConfig, got {type(config).__name__}")
    c = config
    body = _CONFIG_BODY.pack(
        hp.CONFIG_MAGIC, hp.VERSION, hp.KIND_CONFIG, LINK_MODES.index(c.mode), 0, c.session_id,
        *(JOINTS.index(j) for j in c.joint_order), *c.signs, c.device_time_us, c.rate_hz,
        *c.offsets, *c.q_min, *c.q_max, *c.torque_limit, round(c.state_gap * 1e6), round(c.command_timeout * 1e6),
    )  # fmt: skip
    return body + crc(body)


def decode_config(data: bytes | bytearray | memoryview) -> DeviceConfig:
    """The CONFIG in ``data``; ``ProtocolError`` (and nothing else) for any other input."""
    buf = envelope(data, CONFIG_SIZE, hp.CONFIG_MAGIC, "config")
    _, _, kind, mode, reserved, session, j0, j1, s0, s1, t_us, rate, *x, gap_us, wd_us = _CONFIG_BODY.unpack_from(buf)
    if kind != hp.KIND_CONFIG:
        raise ProtocolError("value", f"a config frame has kind {hp.KIND_CONFIG}, got {kind}")
    if reserved:
        raise ProtocolError("value", f"reserved byte 7 must be zero, got 0x{reserved:02x}")
    if mode >= len(LINK_MODES) or j0 >= len(JOINTS) or j1 >= len(JOINTS):
        raise ProtocolError("value", f"mode must be 0 or 1 and joints 0 (hip) or 1 (knee), got {mode}, {j0}, {j1}")
    return DeviceConfig(session, LINK_MODES[mode], rate, (JOINTS[j0], JOINTS[j1]), (s0, s1),
                        (x[0], x[1]), (x[2], x[3]), (x[4], x[5]), (x[6], x[7]), t_us, gap_us / 1e6,
                        wd_us / 1e6)  # fmt: skip
