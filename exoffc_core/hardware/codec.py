"""What every frame of the wire protocol shares: the version, the CRC-32 trailer, the envelope check, field checks.

Both frame families use it: the loop's STATE/COMMAND frames (``protocol``) and the session
handshake's HELLO/CONFIG frames (``device_config``). Pure: no socket, clock or state.
"""

from __future__ import annotations

import math
import numbers
import operator
import struct
import zlib
from typing import Final, cast

from exoffc_core.errors import ExoffcError

VERSION: Final = 3
"""Protocol version in byte 4 of every frame."""

_CRC = struct.Struct("<I")

REASONS: Final = ("size", "magic", "version", "crc", "value", "session")
"""Every ``ProtocolError.reason``: the decoders check the first five in this order; ``"session"``
is the link's (a valid frame of another session id), since a decoder cannot know the session."""


class ProtocolError(ExoffcError, ValueError):
    """A frame, or a value to encode, breaks the wire protocol. ``reason`` is one of ``REASONS``."""

    def __init__(self, reason: str, message: str) -> None:
        if reason not in REASONS:
            raise ValueError(f"reason must be one of {REASONS}, got {reason!r}")
        super().__init__(reason, message)  # both in args, so the error pickles across processes
        self.reason = reason
        self.message = message

    def __str__(self) -> str:
        return f"{self.message} [reason: {self.reason}]"


def check_uint(name: str, value: object, bits: int) -> int:
    if isinstance(value, bool):
        raise ProtocolError("value", f"{name} must be an integer, got a bool")
    try:
        v = operator.index(value)  # type: ignore[arg-type]  # any object: numpy integers pass, floats raise
    except TypeError:
        raise ProtocolError("value", f"{name} must be an integer, got {type(value).__name__}") from None
    if not 0 <= v < 1 << bits:
        raise ProtocolError("value", f"{name} must be in [0, 2**{bits} - 1], got {v}")
    return v


def check_pair(name: str, value: object, *, finite: bool) -> tuple[float, float]:
    try:
        a, b = cast("tuple[object, object]", value)  # anything else fails to unpack: caught below
        if not all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in (a, b)):
            raise TypeError
        pair = (float(a), float(b))  # type: ignore[arg-type]  # Real, checked just above
    except (TypeError, ValueError, OverflowError):
        raise ProtocolError("value", f"{name} must be two real numbers (hip, knee), got {value!r}") from None
    if finite and not all(math.isfinite(x) for x in pair):
        raise ProtocolError("value", f"{name} must be finite, got {pair}: send zero torque instead")
    return pair


def check_session(value: object) -> int:
    v = check_uint("session_id", value, 32)
    if v == 0:
        raise ProtocolError("value", "session_id must be non-zero (0 means no session); pick a random uint32")
    return v


def check_flag(name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise ProtocolError("value", f"{name} must be a bool, got {value!r}")
    return value


def crc(body: bytes) -> bytes:
    return _CRC.pack(zlib.crc32(body))


def envelope(data: object, size: int, magic: bytes, name: str) -> bytes:
    """``data`` as bytes once size, magic, version and CRC hold; ProtocolError otherwise."""
    if isinstance(data, bytes):
        buf, n = data, len(data)
    else:
        try:  # anything with the buffer protocol; a foreign object's failure is still a bad frame
            view = memoryview(data)  # type: ignore[arg-type]  # any object: one without the buffer protocol raises, caught below
            n = view.nbytes  # not len(): a view cast to "I" has a quarter as many items
            buf = view.tobytes() if n == size else b""  # never copy an oversized datagram
        except Exception:
            msg = f"a {name} frame is bytes-like (bytes, bytearray, memoryview), got {type(data).__name__}"
            raise ProtocolError("size", msg) from None
    if n != size:
        raise ProtocolError("size", f"a {name} frame is {size} bytes, got {n}")
    if buf[:4] != magic:
        raise ProtocolError("magic", f"a {name} frame starts with {magic!r}, got {buf[:4]!r}")
    if buf[4] != VERSION:
        msg = f"protocol version {VERSION} expected, got {buf[4]}: update the firmware or exoffc to match"
        raise ProtocolError("version", msg)
    stored, computed = _CRC.unpack_from(buf, size - 4)[0], zlib.crc32(buf[:-4])
    if stored != computed:
        raise ProtocolError("crc", f"CRC-32 mismatch: frame says 0x{stored:08x}, its bytes give 0x{computed:08x}")
    return buf
