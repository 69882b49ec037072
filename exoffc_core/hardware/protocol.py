"""UDP wire protocol to the exoskeleton, version 3: fixed-size little-endian frames, pure encode/decode.

The byte layout, session handshake, modes, enable/stop semantics and watchdogs are written down
for firmware authors in docs/hardware-protocol.md; this module is its executable form. One frame
per datagram, each starting with magic, version, kind and (at byte 8) the uint32 session id:

- ``StateFrame``, device → host, magic ``b"EXOS"``, ``STATE_SIZE`` = 92 bytes: sequence number,
  the echo of the last accepted command (its seq and host timestamp), device timestamp, q, q̇,
  measured torque, status and fault bits. Angles and torques are in the *device's* frame, by
  device channel; ``DeviceConfig`` maps them to the FORMULATION convention.
- ``CommandFrame``, host → device, magic ``b"EXOC"``, ``COMMAND_SIZE`` = 44 bytes: sequence
  number, host timestamp, torque command, enable, stop. With ``heartbeat=True`` (kind byte
  ``KIND_HEARTBEAT``) it carries no torque and enable is low: the host sends it when idle.
- ``HelloFrame`` (host → device, 36 bytes) and the device's answer, the CONFIG frame
  (``DeviceConfig``, 100 bytes), open a session: ``device_config.py``.

All end in a CRC-32 (``zlib.crc32``, IEEE 802.3) of every byte before it, as a little-endian
uint32. Decoders check size, magic, version, CRC, then field values, in that order, and raise
``ProtocolError`` with ``reason`` in ``REASONS`` and nothing else, whatever they are given, so a
link can count rejections by reason. Nothing here touches a socket, a clock or any state:
ordering (``seq_newer``), timestamps, rates and watchdogs belong to the link. Frames hold tuples
of floats, not numpy arrays: immutable, hashable and comparable with ``==``, which a codec wants.

Non-finite numbers. A state frame with NaN or ±inf in q, q̇ or tau_measured *decodes*. The CRC
shows these are the bytes the device sent, so this is a sensor fault the device reports, not a
link fault. The consumer must treat it as a fault (the supervisor's NONFINITE_STATE: zero
torque), and it sees it in the same tick. Rejecting the frame would instead keep the last good
sample in use until the watchdog fires (10 ms at 1 kHz), and would make a sensor fault look
like a lost datagram in the rejection counts. A command's torque, in contrast, must be finite
(reason ``"value"`` from the constructor, the encoder and the decoder). A host never has a reason
to send a non-finite torque, and a device must never apply one.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import struct
from typing import Final

from exoffc_core.hardware.codec import REASONS as REASONS
from exoffc_core.hardware.codec import (
    VERSION,
    ProtocolError,
    check_flag,
    check_pair,
    check_session,
    check_uint,
    crc,
    envelope,
)

STATE_MAGIC: Final = b"EXOS"
COMMAND_MAGIC: Final = b"EXOC"
"""Protocol version (byte 4 of every frame). Any change of layout or meaning bumps it."""
HELLO_MAGIC: Final = b"EXOH"
CONFIG_MAGIC: Final = b"EXOF"

KIND_STATE: Final = 0x01
KIND_COMMAND: Final = 0x02
KIND_HEARTBEAT: Final = 0x03
"""A command frame from an idle host: no torque, enable low (the device still replies with a state)."""
KIND_HELLO: Final = 0x04
"""The host opens a session (``HelloFrame``)."""
KIND_CONFIG: Final = 0x05
"""The device's answer to a hello (``DeviceConfig``)."""

FLAG_ENABLE: Final = 0x01
"""Command flags byte: the host asks for torque output."""
FLAG_STOP: Final = 0x02
"""Command flags byte: the host asks for a stop, latched on the device (docs/hardware-protocol.md)."""
_FLAG_MASK: Final = FLAG_ENABLE | FLAG_STOP

STATUS_ENABLED: Final = 1 << 0
"""The device is applying the commanded torque (enabled, no stop, no latched fault)."""
STATUS_STOP_LATCHED: Final = 1 << 1
"""A host stop request (or a fault) is latched: zero torque until enable goes low, then high."""
STATUS_STOP_BUTTON: Final = 1 << 2
"""The device's own stop button is pressed (read by the firmware; zero torque while pressed)."""
STATUS_CALIBRATED: Final = 1 << 3
"""The encoders are referenced, so q is absolute. The host must not enable without it."""
STATUS_MASK: Final = STATUS_ENABLED | STATUS_STOP_LATCHED | STATUS_STOP_BUTTON | STATUS_CALIBRATED

FAULT_OVERCURRENT: Final = 1 << 0
FAULT_ENCODER: Final = 1 << 1
FAULT_OVERTEMP: Final = 1 << 2
FAULT_ESTOP: Final = 1 << 3
"""The hardware emergency stop has cut motor power."""
FAULT_UNDERVOLTAGE: Final = 1 << 4
FAULT_JOINT_LIMIT: Final = 1 << 5
"""A hard end-stop switch or the device's own joint-range check tripped."""
FAULT_COMMAND_TIMEOUT: Final = 1 << 6
"""The device's watchdog: no valid command or heartbeat for ``DEVICE_COMMAND_TIMEOUT``."""
FAULT_MASK: Final = (
    FAULT_OVERCURRENT | FAULT_ENCODER | FAULT_OVERTEMP | FAULT_ESTOP
    | FAULT_UNDERVOLTAGE | FAULT_JOINT_LIMIT | FAULT_COMMAND_TIMEOUT
)  # fmt: skip

# Every field sits at a multiple of its own size, so a firmware's packed struct needs no padding.
STATE_FORMAT: Final = "<4sBBHIIIHHQQ6dI"
"""magic, version, kind, reserved, session_id, seq, echo_seq, status, faults, device_time_us,
echo_host_time_us, q[2], qd[2], tau_measured[2], crc."""
COMMAND_FORMAT: Final = "<4sBBBBIIQ2dI"
"""magic, version, kind, flags, reserved, session_id, seq, host_time_us, tau[2], crc."""
STATE_SIZE: Final = struct.calcsize(STATE_FORMAT)
COMMAND_SIZE: Final = struct.calcsize(COMMAND_FORMAT)
_STATE_BODY = struct.Struct(STATE_FORMAT[:-1])
_COMMAND_BODY = struct.Struct(COMMAND_FORMAT[:-1])

SEQ_MODULUS: Final = 1 << 32
HEARTBEAT_INTERVAL: Final = 0.010
"""An idle host sends a heartbeat at least this often [s]: two per device watchdog window."""
DEVICE_COMMAND_TIMEOUT: Final = 0.020
"""The device zeroes torque and latches FAULT_COMMAND_TIMEOUT after this long without a valid command [s]."""

HOST_STATE_TIMEOUT_MIN: Final = 0.010
"""The host watchdog's floor [s] (``host_state_timeout``)."""


@dataclasses.dataclass(frozen=True, slots=True)
class StateFrame:
    """What the device measured at one instant (device → host). Validated when built."""

    session_id: int
    """The session the device is in (the host's hello chose it), uint32, non-zero."""
    seq: int
    """Device sequence number, uint32, +1 per frame sent, wrapping (``seq_newer``)."""
    device_time_us: int
    """Device monotonic clock at sampling [µs], uint64; unrelated to the host's clock."""
    q: tuple[float, float]
    """Joint angles by device channel [rad], device frame (``DeviceConfig`` maps them). May be non-finite."""
    qd: tuple[float, float]
    """Joint rates by device channel [rad/s], device frame."""
    tau_measured: tuple[float, float]
    """Torques the actuators produce, by device channel [N·m], device frame."""
    echo_seq: int = 0
    """The seq of the last command or heartbeat the device accepted in this session (0: none yet)."""
    echo_host_time_us: int = 0
    """That frame's host_time_us, echoed (0: none yet), so the host times round trips on its own clock."""
    status: int = 0
    """uint16 bit field of ``STATUS_*``; undefined bits must be zero."""
    faults: int = 0
    """uint16 bit field of ``FAULT_*``; undefined bits must be zero. Non-zero means zero torque."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "session_id", check_session(self.session_id))
        object.__setattr__(self, "seq", check_uint("seq", self.seq, 32))
        object.__setattr__(self, "echo_seq", check_uint("echo_seq", self.echo_seq, 32))
        object.__setattr__(self, "device_time_us", check_uint("device_time_us [µs]", self.device_time_us, 64))
        object.__setattr__(self, "echo_host_time_us", check_uint("echo_host_time_us [µs]", self.echo_host_time_us, 64))
        for name, unit in (("q", "rad"), ("qd", "rad/s"), ("tau_measured", "N·m")):
            object.__setattr__(self, name, check_pair(f"{name} [{unit}]", getattr(self, name), finite=False))
        for name, mask in (("status", STATUS_MASK), ("faults", FAULT_MASK)):
            bits = check_uint(name, getattr(self, name), 16)
            if bits & ~mask:
                raise ProtocolError("value", f"{name} has undefined bits 0x{bits & ~mask:04x} (defined: 0x{mask:04x})")
            object.__setattr__(self, name, bits)


@dataclasses.dataclass(frozen=True, slots=True)
class CommandFrame:
    """What the host asks of the device (host → device). Validated when built."""

    session_id: int
    """The host's session id (sent in its hello), uint32, non-zero."""
    seq: int
    """Host sequence number, uint32, +1 per frame sent (commands and heartbeats), wrapping."""
    host_time_us: int
    """Host monotonic clock when sent [µs], uint64, > 0 (0 is the echo's "none yet"); unrelated to the device's
    clock."""
    tau: tuple[float, float] = (0.0, 0.0)
    """Torque command by device channel [N·m], device frame, finite. Applied only while enabled."""
    enable: bool = False
    """Torque output wanted. A frame with enable and stop low clears the latch once its causes are gone."""
    stop: bool = False
    """Stop request: zero torque, latched on the device until enable goes low and then high."""
    heartbeat: bool = False
    """An idle host's keep-alive (kind ``KIND_HEARTBEAT``): tau must be zero and enable low."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "session_id", check_session(self.session_id))
        object.__setattr__(self, "seq", check_uint("seq", self.seq, 32))
        object.__setattr__(self, "host_time_us", check_uint("host_time_us [µs]", self.host_time_us, 64))
        if self.host_time_us == 0:
            raise ProtocolError("value", "host_time_us must be > 0 (0 is the state frame's echo for none yet)")
        object.__setattr__(self, "tau", check_pair("tau [N·m]", self.tau, finite=True))
        for name in ("enable", "stop", "heartbeat"):
            check_flag(name, getattr(self, name))
        if self.heartbeat and (self.enable or self.tau != (0.0, 0.0)):
            raise ProtocolError(
                "value",
                f"a heartbeat carries no torque (tau (0, 0), enable False), got tau={self.tau}, "
                f"enable={self.enable}; send heartbeat=False to command torque",
            )


def heartbeat_frame(session_id: int, seq: int, host_time_us: int, *, stop: bool = False) -> CommandFrame:
    """The keep-alive an idle host sends every ``HEARTBEAT_INTERVAL``: no torque, enable low."""
    return CommandFrame(session_id, seq, host_time_us, (0.0, 0.0), enable=False, stop=stop, heartbeat=True)


def encode_state(frame: StateFrame) -> bytes:
    """The ``STATE_SIZE`` bytes of ``frame`` (the emulator's and the firmware's side)."""
    if not isinstance(frame, StateFrame):
        raise ProtocolError("value", f"encode_state takes a StateFrame, got {type(frame).__name__}")
    f = frame
    body = _STATE_BODY.pack(
        STATE_MAGIC, VERSION, KIND_STATE, 0, f.session_id, f.seq, f.echo_seq, f.status, f.faults,
        f.device_time_us, f.echo_host_time_us, *f.q, *f.qd, *f.tau_measured,
    )  # fmt: skip
    return body + crc(body)


def encode_command(frame: CommandFrame) -> bytes:
    """The ``COMMAND_SIZE`` bytes of ``frame`` (kind ``KIND_HEARTBEAT`` when ``frame.heartbeat``)."""
    if not isinstance(frame, CommandFrame):
        raise ProtocolError("value", f"encode_command takes a CommandFrame, got {type(frame).__name__}")
    f = frame
    kind = KIND_HEARTBEAT if f.heartbeat else KIND_COMMAND
    flags = (FLAG_ENABLE if f.enable else 0) | (FLAG_STOP if f.stop else 0)
    tau = (0.0, 0.0) if f.heartbeat else f.tau  # a heartbeat's −0.0 still goes out as zero bytes
    body = _COMMAND_BODY.pack(COMMAND_MAGIC, VERSION, kind, flags, 0, f.session_id, f.seq, f.host_time_us, *tau)
    return body + crc(body)


def decode_state(data: bytes | bytearray | memoryview) -> StateFrame:
    """The state frame in ``data``; ``ProtocolError`` (and nothing else) for any other input.

    Non-finite q, q̇ or tau_measured decode (the module docstring says why): the consumer must
    treat such a frame as a sensor fault.
    """
    buf = envelope(data, STATE_SIZE, STATE_MAGIC, "state")
    _, _, kind, reserved, session, seq, echo, status, faults, t_us, echo_us, *x = _STATE_BODY.unpack_from(buf)
    if kind != KIND_STATE:
        raise ProtocolError("value", f"a state frame has kind {KIND_STATE}, got {kind}")
    if reserved:
        raise ProtocolError("value", f"reserved bytes 6-7 must be zero, got 0x{reserved:04x}")
    q1, q2, qd1, qd2, tau1, tau2 = x
    # the constructor checks the session id and the bit fields
    return StateFrame(session, seq, t_us, (q1, q2), (qd1, qd2), (tau1, tau2), echo, echo_us, status, faults)


def decode_command(data: bytes | bytearray | memoryview) -> CommandFrame:
    """The command or heartbeat frame in ``data``; ``ProtocolError`` (and nothing else) for any other input."""
    buf = envelope(data, COMMAND_SIZE, COMMAND_MAGIC, "command")
    _, _, kind, flags, reserved, session, seq, t_us, tau1, tau2 = _COMMAND_BODY.unpack_from(buf)
    if kind not in (KIND_COMMAND, KIND_HEARTBEAT):
        raise ProtocolError("value", f"a command frame has kind {KIND_COMMAND} or {KIND_HEARTBEAT}, got {kind}")
    if flags & ~_FLAG_MASK:
        raise ProtocolError("value", f"flags has undefined bits 0x{flags & ~_FLAG_MASK:02x}")
    if reserved:
        raise ProtocolError("value", f"reserved byte 7 must be zero, got 0x{reserved:02x}")
    if kind == KIND_HEARTBEAT and buf[24:40] != bytes(16):
        raise ProtocolError("value", "a heartbeat's torque bytes 24-39 must be zero")
    enable, stop = bool(flags & FLAG_ENABLE), bool(flags & FLAG_STOP)
    return CommandFrame(session, seq, t_us, (tau1, tau2), enable, stop, heartbeat=kind == KIND_HEARTBEAT)


STATUS_NAMES: Final = {STATUS_ENABLED: "ENABLED", STATUS_STOP_LATCHED: "STOP_LATCHED",
                       STATUS_STOP_BUTTON: "STOP_BUTTON", STATUS_CALIBRATED: "CALIBRATED"}  # fmt: skip
FAULT_NAMES: Final = {
    FAULT_OVERCURRENT: "OVERCURRENT", FAULT_ENCODER: "ENCODER", FAULT_OVERTEMP: "OVERTEMP", FAULT_ESTOP: "ESTOP",
    FAULT_UNDERVOLTAGE: "UNDERVOLTAGE", FAULT_JOINT_LIMIT: "JOINT_LIMIT", FAULT_COMMAND_TIMEOUT: "COMMAND_TIMEOUT",
}  # fmt: skip


def bit_names(bits: int, names: dict[int, str]) -> list[str]:
    """The names of the set bits of ``bits`` (``STATUS_NAMES`` or ``FAULT_NAMES``), lowest bit first."""
    return [name for mask, name in sorted(names.items()) if bits & mask]


def seq_newer(a: int, b: int) -> bool:
    """True when sequence number ``a`` is newer than ``b`` (serial-number arithmetic, RFC 1982, 32 bits).

    ``a`` is newer when it lies 1 to 2**31 − 1 steps ahead of ``b`` modulo 2**32, so 0 is newer than
    2**32 − 1 (the wrap). A duplicate (a == b) is not newer. Of two numbers exactly 2**31 apart,
    neither is newer: RFC 1982 leaves that pair undefined, and refusing both fails closed.
    """
    a, b = check_uint("a", a, 32), check_uint("b", b, 32)
    return 0 < (a - b) % SEQ_MODULUS < SEQ_MODULUS // 2


def reject_reason(
    session_id: int,
    seq: int,
    time_us: int,
    expected_session: int | None,
    last_seq: int | None,
    last_time_us: int | None,
) -> str | None:
    """Why a receiver drops a decoded frame (docs/hardware-protocol.md, "What a receiver rejects"), or None.

    In order: another session (``"session"``), the last seq again (``"duplicate"``), an older seq
    (``"out_of_order"``), a timestamp not after the last accepted one (``"old_timestamp"``). With
    no baseline yet (``last_seq`` None) only the session is checked. Both ends use it: the host on
    state frames (device time), the device on commands (host time).
    """
    if expected_session is not None and session_id != expected_session:
        return "session"
    if last_seq is None:
        return None
    if seq == last_seq:
        return "duplicate"
    if not seq_newer(seq, last_seq):
        return "out_of_order"
    if last_time_us is not None and time_us <= last_time_us:
        return "old_timestamp"
    return None


def seq_next(seq: int) -> int:
    """The sequence number after ``seq`` (wraps from 2**32 − 1 to 0)."""
    return (check_uint("seq", seq, 32) + 1) % SEQ_MODULUS


def host_state_timeout(period: float) -> float:
    """The host's watchdog: no valid state for longer than this [s] → zero torque, fault latched.

    max(3 periods, 10 ms) for a control (or heartbeat) period ``period`` [s]: 10 ms at 1 kHz, 30 ms
    for an idle host's heartbeat interval. Three periods let two frames in a row be lost.
    """
    if isinstance(period, bool) or not (isinstance(period, numbers.Real) and math.isfinite(period) and period > 0):
        raise ProtocolError("value", f"period must be a finite number of seconds > 0, got {period!r}")
    return max(3.0 * period, HOST_STATE_TIMEOUT_MIN)
