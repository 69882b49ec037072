"""docs/hardware-protocol.md as a test oracle: its frame tables, read from the page, and a receiver built from
them and from the page's rules alone ("What each side rejects", the bit tables), never from the decoders.

``doc_reason(frame, data)`` says what the page says a receiver does with ``data`` offered as that frame
(``"state"``, ``"command"``, ``"hello"``, ``"config"``): ``None`` (accepted) or the first of its check 1
reasons (size, magic, version, crc) and check 2's ``value``. The fuzz test holds every decoder to it.
"""

from __future__ import annotations

import math
import re
import struct
import zlib
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "hardware-protocol.md"
DOC_TYPES = {"char[4]": "4s", "int8": "b", "uint8": "B", "uint16": "H", "uint32": "I", "uint64": "Q", "float64": "d"}


def doc_section(marker: str) -> str:
    text = DOC.read_text(encoding="utf-8")
    m = re.search(rf"<!-- {re.escape(marker)} -->\n(.*?)<!-- /{re.escape(marker)} -->", text, re.DOTALL)
    assert m, f"marker {marker!r} not found in {DOC}"
    return m.group(1)


def doc_rows(marker: str) -> list[tuple[int, int, str, str, str]]:
    """(offset, size, type, field, unit / value) rows of a frame table in the doc."""
    rows = []
    for line in doc_section(marker).splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 5 and cells[0].isdigit():
            rows.append((int(cells[0]), int(cells[1]), cells[2], cells[3], cells[4]))
    return rows


def doc_table(marker: str) -> list[tuple[int, int, str, str]]:
    """(offset, size, type, field) rows of a frame table in the doc."""
    return [r[:4] for r in doc_rows(marker)]


def _defined_mask(heading: str) -> int:
    """The OR of the masks a bit table under ``heading`` defines (status bits, fault bits)."""
    text = DOC.read_text(encoding="utf-8")
    table = text.split(heading, 1)[1].split("\n\n", 2)[1]
    return sum(int(m, 16) for m in re.findall(r"\| `(0x[0-9a-fA-F]{4})` \|", table))


class Frame:
    """One frame kind as its table defines it: the layout, the magic, the version and the kind bytes."""

    def __init__(self, name: str) -> None:
        self.rows = doc_rows(f"table:{name}")
        last = self.rows[-1]
        self.size = last[0] + last[1]
        unit = {r[3]: r[4] for r in self.rows}
        self.magic = re.search(r'`"(\w{4})"`', unit["magic"]).group(1).encode()  # type: ignore[union-attr]
        self.version = int(re.match(r"\d+", unit["version"]).group(0))  # type: ignore[union-attr]
        self.kinds = {int(k, 16): rest.strip() for k, rest in re.findall(r"`(0x[0-9a-f]{2})`\s*\(?(\w*)", unit["kind"])}

    def fields(self, data: bytes) -> dict[str, object]:
        return {f: struct.unpack_from("<" + DOC_TYPES[t], data, o)[0] for o, _, t, f, _ in self.rows}


FRAMES = {name: Frame(name) for name in ("state", "command", "hello", "config")}
STATUS_MASK = _defined_mask("#### Status bits")
FAULT_MASK = _defined_mask("#### Fault bits")


def _finite(*xs: object) -> bool:
    return all(math.isfinite(x) for x in xs)  # type: ignore[arg-type]


def _value_ok(name: str, f: dict[str, object], data: bytes, kind_word: str) -> bool:
    """Check 2 of "What each side rejects", frame by frame, in the page's words."""
    if any(f[k] != 0 for k in f if k.startswith("reserved")) or f["session_id"] == 0:
        return False  # non-zero reserved bytes, a session id of 0
    if name == "state":
        # undefined status or fault bits; NaN in q, q̇ or tau_measured passes ("Non-finite numbers")
        return not (f["status"] & ~STATUS_MASK or f["faults"] & ~FAULT_MASK)
    if name == "command":
        flags = f["flags"]
        if flags & ~0x03 or f["host_time_us"] == 0:  # undefined flag bits; stamped at host time 0
            return False
        if not _finite(f["tau[0]"], f["tau[1]"]):  # a non-finite torque command
            return False
        if kind_word == "heartbeat" and (any(data[24:40]) or flags & 0x01):  # torque bytes or enable in a heartbeat
            return False
        return True
    if name == "hello":
        return _finite(f["rate_hz"]) and f["rate_hz"] > 0  # type: ignore[operator]
    # config: mode 0 or 1, one hip and one knee, signs ±1, finite offsets, a finite rate > 0, non-empty ranges
    # (the table: rad, finite ends, q_max > q_min), torque limits > 0 (finite), state_gap_us and
    # command_timeout_us in the table's ranges.
    ranges = [(f[f"q_min[{c}]"], f[f"q_max[{c}]"]) for c in (0, 1)]
    limits = (f["torque_limit[0]"], f["torque_limit[1]"])
    return (
        f["mode"] in (0, 1)
        and {f["joint[0]"], f["joint[1]"]} == {0, 1}
        and f["sign[0]"] in (1, -1)
        and f["sign[1]"] in (1, -1)
        and _finite(f["offset[0]"], f["offset[1]"], f["rate_hz"], *limits, *(x for r in ranges for x in r))
        and f["rate_hz"] > 0  # type: ignore[operator]
        and all(lo < hi for lo, hi in ranges)  # type: ignore[operator]
        and all(t > 0 for t in limits)  # type: ignore[operator]
        and f["state_gap_us"] <= 500_000  # type: ignore[operator]
        and 20_000 <= f["command_timeout_us"] <= 1_000_000  # type: ignore[operator]
    )


def doc_reason(name: str, data: bytes) -> str | None:
    """What the page says a receiver of frame ``name`` does with ``data``: None (accept) or the reason."""
    frame = FRAMES[name]
    if not isinstance(data, (bytes, bytearray)) or len(data) != frame.size:
        return "size"
    data = bytes(data)
    if data[:4] != frame.magic:
        return "magic"
    if data[4] != frame.version:
        return "version"
    if struct.unpack_from("<I", data, frame.size - 4)[0] != zlib.crc32(data[: frame.size - 4]):
        return "crc"
    f = frame.fields(data)
    if f["kind"] not in frame.kinds:
        return "value"  # a wrong kind byte
    return None if _value_ok(name, f, data, frame.kinds[f["kind"]]) else "value"
