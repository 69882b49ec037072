"""Wire protocol (``hardware_protocol``): round trips, documented layout, rejection reasons, fuzzing, seq_newer."""

from __future__ import annotations

import collections
import itertools
import math
import pickle
import random
import re
import struct
import zlib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exoffc_core import hardware_protocol as hp
from exoffc_core.errors import ExoffcError
from exoffc_core.hardware_protocol import CommandFrame, ProtocolError, StateFrame

DOC = Path(__file__).resolve().parents[1] / "docs" / "hardware-protocol.md"
M32 = 2**32

# The worked examples of docs/hardware-protocol.md, with the values its text gives.
EXAMPLE_STATE = StateFrame(
    seq=1234, device_time_us=5_000_000, q=(3.0, 0.5), qd=(-0.25, 1.5), tau_measured=(12.5, -4.0),
    status=hp.STATUS_ENABLED | hp.STATUS_CALIBRATED, faults=0,
)  # fmt: skip
EXAMPLE_COMMAND = CommandFrame(seq=77, host_time_us=1_000_000_123, tau=(12.5, -4.0), enable=True, stop=False)
EXAMPLE_HEARTBEAT = hp.heartbeat_frame(78, 1_000_010_123)


# -- helpers ----------------------------------------------------------------------------------


def doc_section(marker: str) -> str:
    text = DOC.read_text(encoding="utf-8")
    m = re.search(rf"<!-- {re.escape(marker)} -->\n(.*?)<!-- /{re.escape(marker)} -->", text, re.DOTALL)
    assert m, f"marker {marker!r} not found in {DOC}"
    return m.group(1)


def doc_hex(marker: str) -> bytes:
    """The bytes of a hex dump ``OFFSET: xx xx ...`` between the doc's markers; checks the offsets too."""
    out = bytearray()
    for line in doc_section(marker).splitlines():
        if ":" not in line:
            continue  # the ``` fence
        offset, _, hexpart = line.partition(":")
        assert int(offset, 16) == len(out), f"{marker}: line offset {offset} but {len(out)} bytes so far"
        out += bytes.fromhex(hexpart)
    return bytes(out)


def doc_table(marker: str) -> list[tuple[int, int, str, str]]:
    """(offset, size, type, field) rows of a frame table in the doc."""
    rows = []
    for line in doc_section(marker).splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and cells[0].isdigit():
            rows.append((int(cells[0]), int(cells[1]), cells[2], cells[3]))
    return rows


DOC_TYPES = {"char[4]": "4s", "uint8": "B", "uint16": "H", "uint32": "I", "uint64": "Q", "float64": "d"}


def pack_from_doc(marker: str, values: dict[str, object]) -> bytes:
    """A frame built field by field at the doc's offsets (not the module's formats); crc over bytes before it."""
    rows = doc_table(marker)
    buf = bytearray(rows[-1][0] + rows[-1][1])
    for offset, size, type_, field in rows:
        assert struct.calcsize("<" + DOC_TYPES[type_]) == size, f"{field}: size {size} vs type {type_}"
        value = zlib.crc32(buf[:offset]) if field == "crc" else values[field]
        struct.pack_into("<" + DOC_TYPES[type_], buf, offset, value)
    return bytes(buf)


def state_values(f: StateFrame) -> dict[str, object]:
    v: dict[str, object] = {"magic": b"EXOS", "version": 1, "kind": 0x01, "reserved": 0, "seq": f.seq,
                            "status": f.status, "faults": f.faults, "device_time_us": f.device_time_us}  # fmt: skip
    for name in ("q", "qd", "tau_measured"):
        v[f"{name}[0]"], v[f"{name}[1]"] = getattr(f, name)
    return v


def command_values(f: CommandFrame) -> dict[str, object]:
    tau = (0.0, 0.0) if f.heartbeat else f.tau
    return {"magic": b"EXOC", "version": 1, "kind": 0x03 if f.heartbeat else 0x02,
            "flags": int(f.enable) | int(f.stop) << 1, "reserved": 0, "seq": f.seq,
            "host_time_us": f.host_time_us, "tau[0]": tau[0], "tau[1]": tau[1]}  # fmt: skip


def reseal(buf: bytes | bytearray) -> bytes:
    """``buf`` with its CRC recomputed: a corruption only the field checks can catch."""
    body = bytes(buf[:-4])
    return body + struct.pack("<I", zlib.crc32(body))


def reason(decode, data) -> str:
    with pytest.raises(ProtocolError) as e:
        decode(data)
    return e.value.reason


def flip(buf: bytes, bit: int) -> bytes:
    b = bytearray(buf)
    b[bit // 8] ^= 1 << (bit % 8)
    return bytes(b)


# -- strategies -------------------------------------------------------------------------------

u32 = st.integers(0, M32 - 1)
u64 = st.integers(0, 2**64 - 1)
any_pair = st.tuples(st.floats(), st.floats())  # NaN and ±inf included: a state frame carries them
finite = st.floats(allow_nan=False, allow_infinity=False)
finite_pair = st.tuples(finite, finite)
states = st.builds(
    StateFrame, seq=u32, device_time_us=u64, q=any_pair, qd=any_pair, tau_measured=any_pair,
    status=st.integers(0, 0xFFFF).map(lambda b: b & hp.STATUS_MASK),
    faults=st.integers(0, 0xFFFF).map(lambda b: b & hp.FAULT_MASK),
)  # fmt: skip
commands = st.one_of(
    st.builds(CommandFrame, seq=u32, host_time_us=u64, tau=finite_pair, enable=st.booleans(), stop=st.booleans()),
    st.builds(hp.heartbeat_frame, u32, u64, stop=st.booleans()),
)


# -- sizes, round trips, layout ---------------------------------------------------------------


def test_frame_sizes_are_fixed_and_documented() -> None:
    assert (hp.STATE_SIZE, hp.COMMAND_SIZE) == (76, 44)
    assert len(hp.encode_state(EXAMPLE_STATE)) == hp.STATE_SIZE
    assert len(hp.encode_command(EXAMPLE_COMMAND)) == len(hp.encode_command(EXAMPLE_HEARTBEAT)) == hp.COMMAND_SIZE
    assert hp.STATE_FORMAT.startswith("<") and hp.COMMAND_FORMAT.startswith("<")
    for marker, size in (("table:state", 76), ("table:command", 44)):
        rows = doc_table(marker)
        assert rows[0][0] == 0 and rows[-1][3] == "crc" and rows[-1][0] + rows[-1][1] == size
        for (o, s, _, _), (o_next, _, _, _) in itertools.pairwise(rows):
            assert o + s == o_next, f"{marker}: gap or overlap at offset {o}"
        assert all(o % s == 0 for o, s, t, _ in rows if t != "char[4]"), "every field is naturally aligned"


@settings(max_examples=300, deadline=None)
@given(states)
def test_state_round_trip_is_byte_exact(frame: StateFrame) -> None:
    data = hp.encode_state(frame)
    back = hp.decode_state(data)
    assert hp.encode_state(back) == data  # bit-exact, NaN payloads included
    assert (back.seq, back.device_time_us, back.status, back.faults) == (
        frame.seq, frame.device_time_us, frame.status, frame.faults)  # fmt: skip
    for name in ("q", "qd", "tau_measured"):
        for x, y in zip(getattr(back, name), getattr(frame, name)):
            assert (math.isnan(x) and math.isnan(y)) or x == y


@settings(max_examples=300, deadline=None)
@given(commands)
def test_command_round_trip_is_exact(frame: CommandFrame) -> None:
    data = hp.encode_command(frame)
    assert hp.decode_command(data) == frame
    assert hp.encode_command(hp.decode_command(data)) == data


@settings(max_examples=200, deadline=None)
@given(states)
def test_state_layout_matches_the_documented_table(frame: StateFrame) -> None:
    assert hp.encode_state(frame) == pack_from_doc("table:state", state_values(frame))


@settings(max_examples=200, deadline=None)
@given(commands)
def test_command_layout_matches_the_documented_table(frame: CommandFrame) -> None:
    assert hp.encode_command(frame) == pack_from_doc("table:command", command_values(frame))


@pytest.mark.parametrize(
    ("marker", "frame", "encode", "decode"),
    [("hex:state-example", EXAMPLE_STATE, hp.encode_state, hp.decode_state),
     ("hex:command-example", EXAMPLE_COMMAND, hp.encode_command, hp.decode_command),
     ("hex:heartbeat-example", EXAMPLE_HEARTBEAT, hp.encode_command, hp.decode_command)],
)  # fmt: skip
def test_doc_example_hex_is_the_encoder_output(marker, frame, encode, decode) -> None:
    data = doc_hex(marker)
    assert data == encode(frame)
    assert decode(data) == frame
    assert f"CRC `0x{zlib.crc32(data[:-4]):08x}`" in DOC.read_text(encoding="utf-8")


def test_crc_is_zlib_crc32_and_the_doc_bitwise_algorithm_agrees() -> None:
    def crc32_bitwise(data: bytes) -> int:  # the doc's C function, transcribed
        c = 0xFFFFFFFF
        for byte in data:
            c ^= byte
            for _ in range(8):
                c = (c >> 1) ^ (0xEDB88320 & -(c & 1))
        return c ^ 0xFFFFFFFF

    assert zlib.crc32(b"123456789") == crc32_bitwise(b"123456789") == 0xCBF43926
    for data in (hp.encode_state(EXAMPLE_STATE), hp.encode_command(EXAMPLE_COMMAND)):
        assert struct.unpack("<I", data[-4:])[0] == crc32_bitwise(data[:-4])


def test_decoders_accept_bytes_bytearray_and_any_memoryview() -> None:
    data = hp.encode_state(EXAMPLE_STATE)
    strided = bytearray(2 * len(data))
    strided[::2] = data
    for view in (data, bytearray(data), memoryview(data), memoryview(b"xx" + data + b"yy")[2:-2],
                 memoryview(strided)[::2], memoryview(data).cast("I")):  # fmt: skip
        assert hp.decode_state(view) == EXAMPLE_STATE
    assert hp.decode_command(memoryview(bytearray(hp.encode_command(EXAMPLE_COMMAND)))) == EXAMPLE_COMMAND


def test_non_finite_state_decodes_for_the_supervisor_to_fault() -> None:
    frame = StateFrame(1, 2, (math.nan, 1.0), (math.inf, -math.inf), (0.0, math.nan), faults=hp.FAULT_ENCODER)
    back = hp.decode_state(hp.encode_state(frame))
    assert math.isnan(back.q[0]) and back.qd == (math.inf, -math.inf) and math.isnan(back.tau_measured[1])


# -- rejection reasons, one by one ------------------------------------------------------------

DECODERS = [
    pytest.param(hp.decode_state, hp.encode_state(EXAMPLE_STATE), id="state"),
    pytest.param(hp.decode_command, hp.encode_command(EXAMPLE_COMMAND), id="command"),
    pytest.param(hp.decode_command, hp.encode_command(EXAMPLE_HEARTBEAT), id="heartbeat"),
]


def test_reasons_are_the_documented_fixed_set() -> None:
    assert hp.REASONS == ("size", "magic", "version", "crc", "value")
    e = pickle.loads(pickle.dumps(ProtocolError("crc", "bad")))
    assert (e.reason, e.message) == ("crc", "bad") and isinstance(e, ExoffcError) and isinstance(e, ValueError)
    with pytest.raises(ValueError):
        ProtocolError("other", "not a reason")


@pytest.mark.parametrize(("decode", "data"), DECODERS)
def test_truncated_or_extended_frame_is_size(decode, data: bytes) -> None:
    for n in range(len(data)):
        assert reason(decode, data[:n]) == "size"
    assert reason(decode, data + b"\x00") == "size"
    assert reason(decode, data + data) == "size"


@pytest.mark.parametrize("bad", [None, "EXOS", 76, 44, 3.5, [0] * 76, object()])
def test_non_bytes_input_is_size(bad) -> None:
    assert reason(hp.decode_state, bad) == "size"  # 76 must not become bytes(76)
    assert reason(hp.decode_command, bad) == "size"


def test_a_frame_of_the_other_direction_is_size() -> None:
    assert reason(hp.decode_state, hp.encode_command(EXAMPLE_COMMAND)) == "size"
    assert reason(hp.decode_command, hp.encode_state(EXAMPLE_STATE)) == "size"


@pytest.mark.parametrize(("decode", "data"), DECODERS)
def test_wrong_magic_is_magic_even_when_resealed(decode, data: bytes) -> None:
    for i in range(4):
        b = bytearray(data)
        b[i] ^= 0x20
        assert reason(decode, bytes(b)) == "magic"
        assert reason(decode, reseal(b)) == "magic"
    other = b"EXOC" if data[:4] == b"EXOS" else b"EXOS"
    assert reason(decode, reseal(other + data[4:])) == "magic"


@pytest.mark.parametrize(("decode", "data"), DECODERS)
@pytest.mark.parametrize("version", [0, 2, 255])
def test_wrong_version_is_version_even_when_resealed(decode, data: bytes, version: int) -> None:
    b = bytearray(data)
    b[4] = version
    assert reason(decode, bytes(b)) == "version"
    assert reason(decode, reseal(b)) == "version"


@pytest.mark.parametrize(("decode", "data"), DECODERS)
def test_every_single_bit_flip_is_caught(decode, data: bytes) -> None:
    for bit in range(8 * len(data)):
        expected = "magic" if bit < 32 else "version" if bit < 40 else "crc"
        assert reason(decode, flip(data, bit)) == expected, f"bit {bit}"


@settings(max_examples=100, deadline=None)
@given(states | commands, st.data())
def test_any_single_bit_flip_of_any_frame_is_caught(frame, data) -> None:
    decode, encode = (
        (hp.decode_state, hp.encode_state) if isinstance(frame, StateFrame) else (hp.decode_command, hp.encode_command)
    )
    raw = encode(frame)
    bit = data.draw(st.integers(0, 8 * len(raw) - 1))
    with pytest.raises(ProtocolError):
        decode(flip(raw, bit))


def test_checks_run_in_order_size_magic_version_crc_value() -> None:
    good = hp.encode_state(EXAMPLE_STATE)
    bad_kind = bytearray(good)
    bad_kind[5] = 0x02
    assert reason(hp.decode_state, reseal(bad_kind)) == "value"
    assert reason(hp.decode_state, bytes(bad_kind)) == "crc"  # crc before value
    bad_kind[4] = 9
    assert reason(hp.decode_state, bytes(bad_kind)) == "version"  # version before crc
    bad_kind[0] = 0
    assert reason(hp.decode_state, bytes(bad_kind)) == "magic"  # magic before version
    assert reason(hp.decode_state, bytes(bad_kind[:-1])) == "size"  # size before magic


def _patch(data: bytes, fmt: str, offset: int, value) -> bytes:
    b = bytearray(data)
    struct.pack_into(fmt, b, offset, value)
    return reseal(b)


STATE = hp.encode_state(EXAMPLE_STATE)
COMMAND = hp.encode_command(EXAMPLE_COMMAND)
HEARTBEAT = hp.encode_command(EXAMPLE_HEARTBEAT)


@pytest.mark.parametrize(
    ("decode", "data"),
    [
        pytest.param(hp.decode_state, _patch(STATE, "<B", 5, 0x02), id="state-kind"),
        pytest.param(hp.decode_state, _patch(STATE, "<H", 6, 1), id="state-reserved"),
        pytest.param(hp.decode_state, _patch(STATE, "<H", 12, 1 << 15), id="status-undefined-bit"),
        pytest.param(hp.decode_state, _patch(STATE, "<H", 14, 1 << 7), id="faults-undefined-bit"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<B", 5, 0x01), id="command-kind-state"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<B", 5, 0x00), id="command-kind-zero"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<B", 6, 0x04), id="flags-undefined-bit"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<B", 7, 1), id="command-reserved-7"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<I", 12, 1), id="command-reserved-12"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<d", 24, math.nan), id="tau-nan"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<d", 32, -math.inf), id="tau-inf"),
        pytest.param(hp.decode_command, _patch(HEARTBEAT, "<d", 24, 1.0), id="heartbeat-with-torque"),
        pytest.param(hp.decode_command, _patch(HEARTBEAT, "<d", 32, -0.0), id="heartbeat-negative-zero"),
        pytest.param(hp.decode_command, _patch(HEARTBEAT, "<B", 6, hp.FLAG_ENABLE), id="heartbeat-enabled"),
    ],
)
def test_field_out_of_range_is_value(decode, data: bytes) -> None:
    assert reason(decode, data) == "value"


def test_heartbeat_may_carry_stop() -> None:
    hb = hp.decode_command(_patch(HEARTBEAT, "<B", 6, hp.FLAG_STOP))
    assert hb.heartbeat and hb.stop and not hb.enable and hb.tau == (0.0, 0.0)


# -- encoders and constructors validate --------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [{"seq": -1}, {"seq": M32}, {"seq": 1.0}, {"seq": True}, {"seq": "1"},
     {"device_time_us": -1}, {"device_time_us": 2**64}, {"device_time_us": 1.5},
     {"q": (1.0,)}, {"q": (1.0, 2.0, 3.0)}, {"q": "ab"}, {"qd": None}, {"tau_measured": (True, 0.0)},
     {"q": (10**400, 0.0)}, {"status": 1 << 4}, {"status": -1}, {"faults": 1 << 16}, {"faults": 1 << 7}],
)  # fmt: skip
def test_bad_state_field_raises(kwargs) -> None:
    base = {"seq": 1, "device_time_us": 1, "q": (0.0, 0.0), "qd": (0.0, 0.0), "tau_measured": (0.0, 0.0)}
    with pytest.raises(ProtocolError) as e:
        StateFrame(**{**base, **kwargs})
    assert e.value.reason == "value"


@pytest.mark.parametrize(
    "kwargs",
    [{"seq": M32}, {"host_time_us": -1}, {"tau": (math.nan, 0.0)}, {"tau": (0.0, math.inf)}, {"tau": 1.0},
     {"enable": 1}, {"stop": None}, {"heartbeat": "yes"},
     {"heartbeat": True, "tau": (1.0, 0.0)}, {"heartbeat": True, "enable": True}],
)  # fmt: skip
def test_bad_command_field_raises(kwargs) -> None:
    with pytest.raises(ProtocolError) as e:
        CommandFrame(**{"seq": 1, "host_time_us": 1, **kwargs})
    assert e.value.reason == "value"


def test_encoders_refuse_the_wrong_object() -> None:
    with pytest.raises(ProtocolError):
        hp.encode_state(EXAMPLE_COMMAND)  # type: ignore[arg-type]
    with pytest.raises(ProtocolError):
        hp.encode_command(EXAMPLE_STATE)  # type: ignore[arg-type]
    with pytest.raises(ValueError):  # ProtocolError is a ValueError too
        hp.encode_command(None)  # type: ignore[arg-type]


def test_constructors_normalise_numpy_and_keep_negative_zero() -> None:
    np = pytest.importorskip("numpy")
    f = StateFrame(np.uint32(5), np.int64(7), np.array([1.0, 2.0]), [np.float32(0.5), 0], (0.0, -0.0))
    assert f.seq == 5 and type(f.seq) is int and f.q == (1.0, 2.0) and f.qd == (0.5, 0.0)
    assert all(type(x) is float for x in f.q + f.qd + f.tau_measured)
    cmd = CommandFrame(1, 1, (-0.0, 0.0), enable=True)
    assert hp.encode_command(cmd)[24:32] == struct.pack("<d", -0.0)
    assert hp.encode_command(CommandFrame(1, 1, (-0.0, 0.0), heartbeat=True))[24:40] == bytes(16)


# -- fuzz -------------------------------------------------------------------------------------


def _random_state(rng: random.Random) -> StateFrame:
    def pair() -> tuple[float, float]:
        return tuple(rng.choice([rng.uniform(-10, 10), math.nan, math.inf, -0.0, 0.0, 1e308]) for _ in range(2))

    return StateFrame(rng.getrandbits(32), rng.getrandbits(64), pair(), pair(), pair(),
                      rng.getrandbits(16) & hp.STATUS_MASK, rng.getrandbits(16) & hp.FAULT_MASK)  # fmt: skip


def _random_command(rng: random.Random) -> CommandFrame:
    if rng.random() < 0.3:
        return hp.heartbeat_frame(rng.getrandbits(32), rng.getrandbits(64), stop=rng.random() < 0.5)
    tau = (rng.uniform(-100, 100), rng.choice([rng.uniform(-100, 100), -0.0, 0.0]))
    return CommandFrame(rng.getrandbits(32), rng.getrandbits(64), tau, rng.random() < 0.5, rng.random() < 0.5)


def _random_bytes(rng: random.Random) -> bytes:
    """Random bytes: any length, the right length, a right header, a good CRC, or a valid-looking frame."""
    size = rng.choice([hp.STATE_SIZE, hp.COMMAND_SIZE])
    style = rng.randrange(5)
    if style == 0:
        return rng.randbytes(rng.randint(0, 200))
    if style == 4:  # well-formed header and bits, arbitrary float bit patterns (NaN payloads, subnormals, ...)
        if size == hp.STATE_SIZE:
            bits = (rng.getrandbits(16) & hp.STATUS_MASK, rng.getrandbits(16) & hp.FAULT_MASK)
            head = struct.pack("<4sBBHIHHQ", b"EXOS", 1, 1, 0, rng.getrandbits(32), *bits, rng.getrandbits(64))
            return reseal(head + rng.randbytes(48 + 4))
        seq, flags, t_us = rng.getrandbits(32), rng.getrandbits(2), rng.getrandbits(64)
        head = struct.pack("<4sBBBBIIQ", b"EXOC", 1, 2, flags, 0, seq, 0, t_us)
        return reseal(head + rng.randbytes(16 + 4))
    data = rng.randbytes(size)
    if style >= 2:
        data = (b"EXOS" if size == hp.STATE_SIZE else b"EXOC") + bytes([hp.VERSION]) + data[5:]
    if style == 3:
        data = reseal(data)
    return data


def _mutate(rng: random.Random, frames: list[bytes]) -> bytes:
    a = rng.choice(frames)
    op = rng.randrange(5)
    if op == 0:  # bit flips
        b = bytearray(a)
        for _ in range(rng.randint(1, 8)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        return bytes(b)
    if op == 1:  # truncate
        return a[: rng.randrange(len(a))]
    if op == 2:  # extend
        return a + rng.randbytes(rng.randint(1, 8))
    if op == 3:  # splice two frames, maybe of both directions
        b = rng.choice(frames)
        return a[: rng.randrange(len(a) + 1)] + b[rng.randrange(len(b) + 1) :]
    b = bytearray(a)  # overwrite a run of bytes
    i = rng.randrange(len(b))
    b[i : i + rng.randint(1, 8)] = rng.randbytes(rng.randint(1, 8))
    return bytes(b)


def test_fuzzed_bytes_and_mutated_frames_never_crash_the_decoders() -> None:
    rng = random.Random(6)
    decoders = ((hp.decode_state, hp.encode_state), (hp.decode_command, hp.encode_command))
    counts: collections.Counter[str] = collections.Counter()

    def feed(data: bytes, sources: set[bytes] | None) -> None:
        for decode, encode in decoders:
            try:
                frame = decode(data)
            except ProtocolError as e:  # anything else propagates and fails the test
                assert e.reason in hp.REASONS
                counts[e.reason] += 1
                continue
            counts["decoded"] += 1
            assert encode(frame) == data  # what decodes is canonical: it re-encodes to the same bytes
            if sources is not None:  # a mutation without a recomputed CRC decodes only to a frame it came from
                assert data in sources, "a corrupted frame decoded to a frame that was never sent"

    n_random = n_mutated = 20_000
    for _ in range(n_random):
        feed(_random_bytes(rng), None)
    for _ in range(n_mutated // 200):  # fresh valid frames every 200 mutations
        frames = [hp.encode_state(_random_state(rng)) for _ in range(4)]
        frames += [hp.encode_command(_random_command(rng)) for _ in range(4)]
        for _ in range(200):
            feed(_mutate(rng, frames), set(frames))
    print(f"\nfuzzed {n_random} random and {n_mutated} mutated inputs, each through both decoders: "
          f"{counts['decoded']} decoded; rejections by reason "
          f"{ {r: counts[r] for r in hp.REASONS} }")  # fmt: skip
    assert sum(counts.values()) == 2 * (n_random + n_mutated)
    assert all(counts[r] > 0 for r in hp.REASONS) and counts["decoded"] > 0


# -- sequence numbers and timing helpers -------------------------------------------------------


@given(u32)
def test_seq_newer_is_irreflexive_and_the_next_is_newer(a: int) -> None:
    assert not hp.seq_newer(a, a)
    assert hp.seq_newer(hp.seq_next(a), a) and not hp.seq_newer(a, hp.seq_next(a))


@given(u32, u32)
def test_seq_newer_is_antisymmetric_and_total_except_half_way(a: int, b: int) -> None:
    assert not (hp.seq_newer(a, b) and hp.seq_newer(b, a))
    if a != b and (a - b) % M32 != M32 // 2:
        assert hp.seq_newer(a, b) != hp.seq_newer(b, a)


@given(u32, st.integers(1, M32 - 1))
def test_seq_newer_means_less_than_half_the_ring_ahead(b: int, d: int) -> None:
    assert hp.seq_newer((b + d) % M32, b) == (d < M32 // 2)


@given(u32, u32, u32)
def test_seq_newer_is_shift_invariant(a: int, b: int, k: int) -> None:
    assert hp.seq_newer(a, b) == hp.seq_newer((a + k) % M32, (b + k) % M32)


def test_seq_newer_across_the_wrap() -> None:
    assert hp.seq_newer(0, M32 - 1) and hp.seq_newer(5, M32 - 10) and not hp.seq_newer(M32 - 1, 0)
    assert hp.seq_next(M32 - 1) == 0
    assert not hp.seq_newer(M32 // 2, 0) and not hp.seq_newer(0, M32 // 2)
    assert hp.seq_newer(M32 // 2 - 1, 0) and hp.seq_newer(0, M32 // 2 + 1)


@pytest.mark.parametrize(("a", "b"), [(-1, 0), (0, M32), (1.0, 0), (True, 0)])
def test_seq_newer_out_of_range_raises(a, b) -> None:
    with pytest.raises(ProtocolError):
        hp.seq_newer(a, b)
    with pytest.raises(ProtocolError):
        hp.seq_newer(b, a)


def test_host_watchdog_timeout_is_max_of_3_periods_and_20_ms() -> None:
    assert hp.host_state_timeout(0.001) == 0.020
    assert hp.host_state_timeout(hp.HEARTBEAT_INTERVAL) == pytest.approx(0.030)
    assert hp.HEARTBEAT_INTERVAL < hp.DEVICE_COMMAND_TIMEOUT / 1.5  # a lost heartbeat does not trip the device
    for bad in (0.0, -1.0, math.nan, math.inf, "1", True):
        with pytest.raises(ProtocolError):
            hp.host_state_timeout(bad)  # type: ignore[arg-type]
