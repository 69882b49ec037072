"""Wire protocol v3 (``hardware_protocol``, ``device_config``): round trips, documented layout, rejection reasons,
fuzzing, the channel mapping and limits, seq_newer, the host watchdog."""

from __future__ import annotations

import collections
import dataclasses
import itertools
import math
import pickle
import random
import struct
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from protocol_doc import DOC, DOC_TYPES, doc_reason, doc_section, doc_table

from exoffc_core.errors import ExoffcError
from exoffc_core.hardware import device_config as dc
from exoffc_core.hardware import protocol as hp
from exoffc_core.hardware.protocol import CommandFrame, ProtocolError, StateFrame

M32 = 2**32

# The worked examples of docs/hardware-protocol.md, with the values its text gives.
SESSION = 0x1234ABCD
EXAMPLE_STATE = StateFrame(
    session_id=SESSION, seq=1234, device_time_us=5_000_000, q=(3.0, 0.5), qd=(-0.25, 1.5), tau_measured=(12.5, -4.0),
    echo_seq=77, echo_host_time_us=1_000_000_123, status=hp.STATUS_ENABLED | hp.STATUS_CALIBRATED, faults=0,
)  # fmt: skip
EXAMPLE_COMMAND = CommandFrame(SESSION, seq=77, host_time_us=1_000_000_123, tau=(12.5, -4.0), enable=True, stop=False)
EXAMPLE_HEARTBEAT = hp.heartbeat_frame(SESSION, 78, 1_000_010_123)
EXAMPLE_HELLO = dc.HelloFrame(SESSION, 999_000_000, 1000.0)
EXAMPLE_CONFIG = dc.DeviceConfig(
    SESSION, "free-running", 1000.0, ("knee", "hip"), (-1, 1), (math.pi, 0.0),
    (math.radians(60.0), math.radians(90.0)), (math.radians(180.0), math.radians(270.0)), (80.0, 100.0), 42,
    state_gap=0.1, command_timeout=0.02,
)  # fmt: skip


# -- helpers ----------------------------------------------------------------------------------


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
    v: dict[str, object] = {"magic": b"EXOS", "version": 3, "kind": 0x01, "reserved": 0, "session_id": f.session_id,
                            "seq": f.seq, "echo_seq": f.echo_seq, "status": f.status, "faults": f.faults,
                            "device_time_us": f.device_time_us, "echo_host_time_us": f.echo_host_time_us}  # fmt: skip
    for name in ("q", "qd", "tau_measured"):
        v[f"{name}[0]"], v[f"{name}[1]"] = getattr(f, name)
    return v


def command_values(f: CommandFrame) -> dict[str, object]:
    tau = (0.0, 0.0) if f.heartbeat else f.tau
    return {"magic": b"EXOC", "version": 3, "kind": 0x03 if f.heartbeat else 0x02,
            "flags": int(f.enable) | int(f.stop) << 1, "reserved": 0, "session_id": f.session_id, "seq": f.seq,
            "host_time_us": f.host_time_us, "tau[0]": tau[0], "tau[1]": tau[1]}  # fmt: skip


def hello_values(f: dc.HelloFrame) -> dict[str, object]:
    return {"magic": b"EXOH", "version": 3, "kind": 0x04, "reserved": 0, "session_id": f.session_id,
            "reserved2": 0, "host_time_us": f.host_time_us, "rate_hz": f.rate_hz}  # fmt: skip


def config_values(c: dc.DeviceConfig) -> dict[str, object]:
    v: dict[str, object] = {"magic": b"EXOF", "version": 3, "kind": 0x05, "mode": dc.LINK_MODES.index(c.mode),
                            "reserved": 0, "session_id": c.session_id, "device_time_us": c.device_time_us,
                            "rate_hz": c.rate_hz, "state_gap_us": round(c.state_gap * 1e6),
                            "command_timeout_us": round(c.command_timeout * 1e6)}  # fmt: skip
    for name in ("joint", "sign", "offset", "q_min", "q_max", "torque_limit"):
        values = {"joint": [dc.JOINTS.index(j) for j in c.joint_order], "sign": c.signs, "offset": c.offsets}.get(
            name, getattr(c, name, None)
        )
        v[f"{name}[0]"], v[f"{name}[1]"] = values
    return v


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
sessions = st.integers(1, M32 - 1)
u64 = st.integers(0, 2**64 - 1)
host_times = st.integers(1, 2**64 - 1)  # a command's host_time_us is > 0 (0 is the echo's "none yet")
any_pair = st.tuples(st.floats(), st.floats())  # NaN and ±inf included: a state frame carries them
finite = st.floats(allow_nan=False, allow_infinity=False)
finite_pair = st.tuples(finite, finite)
states = st.builds(
    StateFrame, session_id=sessions, seq=u32, device_time_us=u64, q=any_pair, qd=any_pair, tau_measured=any_pair,
    echo_seq=u32, echo_host_time_us=u64,
    status=st.integers(0, 0xFFFF).map(lambda b: b & hp.STATUS_MASK),
    faults=st.integers(0, 0xFFFF).map(lambda b: b & hp.FAULT_MASK),
)  # fmt: skip
commands = st.one_of(
    st.builds(CommandFrame, session_id=sessions, seq=u32, host_time_us=host_times, tau=finite_pair,
              enable=st.booleans(), stop=st.booleans()),
    st.builds(hp.heartbeat_frame, sessions, u32, host_times, stop=st.booleans()),
)  # fmt: skip
rates = st.floats(1e-3, 1e6)
hellos = st.builds(dc.HelloFrame, sessions, u64, rates)
angles = st.floats(-10.0, 10.0)


@st.composite
def configs(draw) -> dc.DeviceConfig:
    lo = (draw(angles), draw(angles))
    hi = tuple(a + draw(st.floats(1e-3, 10.0)) for a in lo)
    return dc.DeviceConfig(
        draw(sessions), draw(st.sampled_from(dc.LINK_MODES)), draw(rates),
        draw(st.sampled_from([("hip", "knee"), ("knee", "hip")])),
        (draw(st.sampled_from([1, -1])), draw(st.sampled_from([1, -1]))), (draw(angles), draw(angles)), lo, hi,
        (draw(st.floats(1e-3, 1e4)), draw(st.floats(1e-3, 1e4))), draw(u64),
        draw(st.integers(0, 500_000)) / 1e6, draw(st.integers(20_000, 1_000_000)) / 1e6,
    )  # fmt: skip


# -- sizes, round trips, layout ---------------------------------------------------------------


def test_frame_sizes_are_fixed_and_documented() -> None:
    assert (hp.STATE_SIZE, hp.COMMAND_SIZE, dc.HELLO_SIZE, dc.CONFIG_SIZE) == (92, 44, 36, 108)
    assert (
        len(dc.encode_hello(EXAMPLE_HELLO)) == dc.HELLO_SIZE and len(dc.encode_config(EXAMPLE_CONFIG)) == dc.CONFIG_SIZE
    )
    assert len(hp.encode_state(EXAMPLE_STATE)) == hp.STATE_SIZE
    assert len(hp.encode_command(EXAMPLE_COMMAND)) == len(hp.encode_command(EXAMPLE_HEARTBEAT)) == hp.COMMAND_SIZE
    assert hp.STATE_FORMAT.startswith("<") and hp.COMMAND_FORMAT.startswith("<")
    for marker, size in (("table:state", 92), ("table:command", 44), ("table:hello", 36), ("table:config", 108)):
        rows = doc_table(marker)
        assert rows[0][0] == 0 and rows[-1][3] == "crc" and rows[-1][0] + rows[-1][1] == size
        for (o, s, _, _), (o_next, _, _, _) in itertools.pairwise(rows):
            assert o + s == o_next, f"{marker}: gap or overlap at offset {o}"
        assert all(o % s == 0 for o, s, t, _ in rows if t != "char[4]"), "every field is naturally aligned"
        assert [r[3] for r in rows[:3]] == ["magic", "version", "kind"]
        assert [r[1:] for r in rows if r[0] == 8] == [(4, "uint32", "session_id")], f"{marker}: session id at byte 8"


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


@settings(max_examples=200, deadline=None)
@given(hellos)
def test_hello_round_trip_and_layout(frame: dc.HelloFrame) -> None:
    data = dc.encode_hello(frame)
    assert dc.decode_hello(data) == frame and data == pack_from_doc("table:hello", hello_values(frame))


@settings(max_examples=200, deadline=None)
@given(configs())
def test_config_round_trip_and_layout(config: dc.DeviceConfig) -> None:
    data = dc.encode_config(config)
    assert dc.decode_config(data) == config and data == pack_from_doc("table:config", config_values(config))


@pytest.mark.parametrize(
    ("marker", "frame", "encode", "decode"),
    [("hex:state-example", EXAMPLE_STATE, hp.encode_state, hp.decode_state),
     ("hex:hello-example", EXAMPLE_HELLO, dc.encode_hello, dc.decode_hello),
     ("hex:config-example", EXAMPLE_CONFIG, dc.encode_config, dc.decode_config),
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
    frame = StateFrame(9, 1, 2, (math.nan, 1.0), (math.inf, -math.inf), (0.0, math.nan), faults=hp.FAULT_ENCODER)
    back = hp.decode_state(hp.encode_state(frame))
    assert math.isnan(back.q[0]) and back.qd == (math.inf, -math.inf) and math.isnan(back.tau_measured[1])


# -- rejection reasons, one by one ------------------------------------------------------------

DECODERS = [
    pytest.param(hp.decode_state, hp.encode_state(EXAMPLE_STATE), id="state"),
    pytest.param(hp.decode_command, hp.encode_command(EXAMPLE_COMMAND), id="command"),
    pytest.param(hp.decode_command, hp.encode_command(EXAMPLE_HEARTBEAT), id="heartbeat"),
    pytest.param(dc.decode_hello, dc.encode_hello(EXAMPLE_HELLO), id="hello"),
    pytest.param(dc.decode_config, dc.encode_config(EXAMPLE_CONFIG), id="config"),
]


def test_reasons_are_the_documented_fixed_set() -> None:
    assert hp.REASONS == ("size", "magic", "version", "crc", "value", "session")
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
    for other in (b"EXOC", b"EXOS", b"EXOH", b"EXOF"):
        if other != data[:4]:
            assert reason(decode, reseal(other + data[4:])) == "magic"


@pytest.mark.parametrize(("decode", "data"), DECODERS)
@pytest.mark.parametrize("version", [0, 1, 2, 4, 255])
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
HELLO = dc.encode_hello(EXAMPLE_HELLO)
CONFIG = dc.encode_config(EXAMPLE_CONFIG)


@pytest.mark.parametrize(
    ("decode", "data"),
    [
        pytest.param(hp.decode_state, _patch(STATE, "<B", 5, 0x02), id="state-kind"),
        pytest.param(hp.decode_state, _patch(STATE, "<H", 6, 1), id="state-reserved"),
        pytest.param(hp.decode_state, _patch(STATE, "<I", 8, 0), id="state-session-zero"),
        pytest.param(hp.decode_state, _patch(STATE, "<H", 20, 1 << 15), id="status-undefined-bit"),
        pytest.param(hp.decode_state, _patch(STATE, "<H", 22, 1 << 7), id="faults-undefined-bit"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<B", 5, 0x01), id="command-kind-state"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<B", 5, 0x00), id="command-kind-zero"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<B", 6, 0x04), id="flags-undefined-bit"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<B", 7, 1), id="command-reserved-7"),
        pytest.param(hp.decode_command, _patch(COMMAND, "<I", 8, 0), id="command-session-zero"),
        pytest.param(dc.decode_hello, _patch(HELLO, "<B", 5, 0x05), id="hello-kind"),
        pytest.param(dc.decode_hello, _patch(HELLO, "<I", 12, 1), id="hello-reserved"),
        pytest.param(dc.decode_hello, _patch(HELLO, "<d", 24, 0.0), id="hello-rate-zero"),
        pytest.param(dc.decode_hello, _patch(HELLO, "<d", 24, math.nan), id="hello-rate-nan"),
        pytest.param(dc.decode_config, _patch(CONFIG, "<B", 6, 2), id="config-mode"),
        pytest.param(dc.decode_config, _patch(CONFIG, "<B", 13, 1), id="config-joint-twice"),
        pytest.param(dc.decode_config, _patch(CONFIG, "<B", 12, 7), id="config-joint-unknown"),
        pytest.param(dc.decode_config, _patch(CONFIG, "<b", 14, 0), id="config-sign-zero"),
        pytest.param(dc.decode_config, _patch(CONFIG, "<d", 32, math.inf), id="config-offset-inf"),
        pytest.param(dc.decode_config, _patch(CONFIG, "<d", 48, 9.0), id="config-range-empty"),
        pytest.param(dc.decode_config, _patch(CONFIG, "<d", 80, 0.0), id="config-torque-zero"),
        pytest.param(dc.decode_config, _patch(CONFIG, "<d", 24, -1.0), id="config-rate-negative"),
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
     {"q": (10**400, 0.0)}, {"session_id": 0}, {"session_id": M32}, {"echo_seq": -1}, {"echo_host_time_us": 2**64},
     {"status": 1 << 4}, {"status": -1}, {"faults": 1 << 16}, {"faults": 1 << 7}],
)  # fmt: skip
def test_bad_state_field_raises(kwargs) -> None:
    base = {
        "session_id": 1,
        "seq": 1,
        "device_time_us": 1,
        "q": (0.0, 0.0),
        "qd": (0.0, 0.0),
        "tau_measured": (0.0, 0.0),
    }
    with pytest.raises(ProtocolError) as e:
        StateFrame(**{**base, **kwargs})
    assert e.value.reason == "value"


@pytest.mark.parametrize(
    "kwargs",
    [{"seq": M32}, {"session_id": 0}, {"session_id": -1}, {"host_time_us": -1}, {"host_time_us": 0},
     {"tau": (math.nan, 0.0)}, {"tau": (0.0, math.inf)}, {"tau": 1.0}, {"enable": 1}, {"stop": None},
     {"heartbeat": "yes"}, {"heartbeat": True, "tau": (1.0, 0.0)}, {"heartbeat": True, "enable": True}],
)  # fmt: skip
def test_bad_command_field_raises(kwargs) -> None:
    with pytest.raises(ProtocolError) as e:
        CommandFrame(**{"session_id": 1, "seq": 1, "host_time_us": 1, **kwargs})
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
    f = StateFrame(np.uint32(3), np.uint32(5), np.int64(7), np.array([1.0, 2.0]), [np.float32(0.5), 0], (0.0, -0.0))
    assert f.seq == 5 and type(f.seq) is int and f.q == (1.0, 2.0) and f.qd == (0.5, 0.0)
    assert all(type(x) is float for x in f.q + f.qd + f.tau_measured)
    cmd = CommandFrame(1, 1, 1, (-0.0, 0.0), enable=True)
    assert hp.encode_command(cmd)[24:32] == struct.pack("<d", -0.0)
    assert hp.encode_command(CommandFrame(1, 1, 1, (-0.0, 0.0), heartbeat=True))[24:40] == bytes(16)


# -- fuzz -------------------------------------------------------------------------------------


def _random_state(rng: random.Random) -> StateFrame:
    def pair() -> tuple[float, float]:
        return tuple(rng.choice([rng.uniform(-10, 10), math.nan, math.inf, -0.0, 0.0, 1e308]) for _ in range(2))

    return StateFrame(rng.randrange(1, M32), rng.getrandbits(32), rng.getrandbits(64), pair(), pair(), pair(),
                      rng.getrandbits(32), rng.getrandbits(64), rng.getrandbits(16) & hp.STATUS_MASK,
                      rng.getrandbits(16) & hp.FAULT_MASK)  # fmt: skip


def _random_command(rng: random.Random) -> CommandFrame:
    if rng.random() < 0.3:
        return hp.heartbeat_frame(
            rng.randrange(1, M32), rng.getrandbits(32), rng.getrandbits(64), stop=rng.random() < 0.5
        )
    tau = (rng.uniform(-100, 100), rng.choice([rng.uniform(-100, 100), -0.0, 0.0]))
    return CommandFrame(rng.randrange(1, M32), rng.getrandbits(32), rng.getrandbits(64) or 1, tau, rng.random() < 0.5,
                        rng.random() < 0.5)  # fmt: skip


def _random_hello(rng: random.Random) -> dc.HelloFrame:
    return dc.HelloFrame(rng.randrange(1, M32), rng.getrandbits(64), rng.choice([1000.0, 500.0, rng.uniform(1, 1e4)]))


def _random_config(rng: random.Random) -> dc.DeviceConfig:
    lo = (rng.uniform(-4, 4), rng.uniform(-4, 4))
    return dc.DeviceConfig(
        rng.randrange(1, M32), rng.choice(dc.LINK_MODES), rng.uniform(1, 1e4),
        rng.choice([("hip", "knee"), ("knee", "hip")]),
        (rng.choice([1, -1]), rng.choice([1, -1])), (rng.uniform(-4, 4), rng.uniform(-4, 4)), lo,
        (lo[0] + rng.uniform(0.1, 3), lo[1] + rng.uniform(0.1, 3)), (rng.uniform(1, 200), rng.uniform(1, 200)),
        rng.getrandbits(64), rng.randint(0, 500_000) / 1e6, rng.randint(20_000, 1_000_000) / 1e6,
    )  # fmt: skip


CODECS = (
    (hp.decode_state, hp.encode_state, _random_state),
    (hp.decode_command, hp.encode_command, _random_command),
    (dc.decode_hello, dc.encode_hello, _random_hello),
    (dc.decode_config, dc.encode_config, _random_config),
)
SIZES = (hp.STATE_SIZE, hp.COMMAND_SIZE, dc.HELLO_SIZE, dc.CONFIG_SIZE)
MAGICS = (b"EXOS", b"EXOC", b"EXOH", b"EXOF")


def _random_bytes(rng: random.Random) -> bytes:
    """Random bytes: any length, the right length, a right header, a good CRC, or a valid-looking frame."""
    kind = rng.randrange(4)
    size, magic = SIZES[kind], MAGICS[kind]
    style = rng.randrange(5)
    if style == 0:
        return rng.randbytes(rng.randint(0, 200))
    if style == 4:  # a valid frame with its payload (floats, bits, ids) overwritten at random, resealed
        data = bytearray(CODECS[kind][1](CODECS[kind][2](rng)))
        data[8:-4] = rng.randbytes(size - 12)
        return reseal(data)
    data = rng.randbytes(size)
    if style >= 2:
        data = magic + bytes([hp.VERSION]) + data[5:]
    if style == 3:
        data = reseal(data)
    return data


def _mutate(rng: random.Random, frames: list[bytes]) -> tuple[bytes, int | None, int]:
    """A mutation of one of ``frames``: (bytes, the flipped bit if exactly one bit was flipped, source index)."""
    k = rng.randrange(len(frames))
    a = frames[k]
    op = rng.randrange(6)
    if op <= 1:  # bit flips: one (op 0) or several
        if op == 0:
            bit = rng.randrange(8 * len(a))
            return flip(a, bit), bit, k
        b = bytearray(a)
        for _ in range(rng.randint(2, 8)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        return bytes(b), None, k
    if op == 2:  # truncate
        return a[: rng.randrange(len(a))], None, k
    if op == 3:  # extend
        return a + rng.randbytes(rng.randint(1, 8)), None, k
    if op == 4:  # splice two frames, maybe of both directions
        b = rng.choice(frames)
        return a[: rng.randrange(len(a) + 1)] + b[rng.randrange(len(b) + 1) :], None, k
    b = bytearray(a)  # overwrite a run of bytes
    i = rng.randrange(len(b))
    b[i : i + rng.randint(1, 8)] = rng.randbytes(rng.randint(1, 8))
    return bytes(b), None, k


ORACLE_NAMES = ("state", "command", "hello", "config")
"""The doc's frame of each of ``CODECS``' decoders."""


def _feed(data: bytes, counts: collections.Counter) -> list[bool]:
    """Run ``data`` through every decoder; count outcomes; anything but a ProtocolError propagates. Each verdict
    is the doc's (``protocol_doc.doc_reason``): what it accepts and no more, rejected for the doc's reason."""
    decoded = []
    for (decode, encode, _), name in zip(CODECS, ORACLE_NAMES):
        expected = doc_reason(name, data)
        try:
            frame = decode(data)
        except ProtocolError as e:
            assert e.reason in hp.REASONS[:5], e.reason  # "session" is the link's, never a decoder's
            assert e.reason == expected, f"{name}: the decoder says {e.reason!r}, the doc {expected!r}: {data.hex()}"
            counts[e.reason] += 1
            decoded.append(False)
            continue
        assert expected is None, f"{name}: decoded, but the doc rejects it ({expected}): {data.hex()}"
        counts["decoded"] += 1
        assert encode(frame) == data  # what decodes is canonical: it re-encodes to the same bytes
        decoded.append(True)
    return decoded


FUZZ_RANDOM = 20_000
FUZZ_MUTATED = 200_000


@pytest.mark.slow
def test_fuzzed_bytes_and_mutated_frames_never_crash_the_decoders(record_property) -> None:
    rng = random.Random(6)
    counts: collections.Counter[str] = collections.Counter()
    for _ in range(FUZZ_RANDOM):
        _feed(_random_bytes(rng), counts)
    random_counts = dict(counts)
    counts.clear()
    flips = collections.Counter()
    for _ in range(FUZZ_MUTATED // 200):  # fresh valid frames of all four kinds every 200 mutations
        frames = [encode(make(rng)) for _, encode, make in CODECS for _ in range(2)]
        for _ in range(200):
            data, bit, _ = _mutate(rng, frames)
            resealed = bit is None and len(data) in SIZES and rng.random() < 0.5
            if resealed:  # a corruption with its CRC recomputed: only the field checks can catch it
                data, bit = reseal(data), None
            before = sum(counts[r] for r in hp.REASONS)
            decoded = _feed(data, counts)
            # a mutation without a recomputed CRC decodes only to a frame it came from
            assert resealed or not any(decoded) or data in frames, "a corrupted frame decoded to one never sent"
            flips["resealed"] += resealed
            flips["resealed_decoded"] += resealed and any(decoded)
            if bit is not None:  # one bit flipped: its own decoder rejects it, by magic, version or CRC
                assert not any(decoded)
                flips["single"] += 1
                flips["crc" if bit >= 40 else "header"] += 1
            assert sum(counts[r] for r in hp.REASONS) - before == len(CODECS) - sum(decoded)
    total = len(CODECS) * (FUZZ_RANDOM + FUZZ_MUTATED)
    print(f"\nfuzzed {FUZZ_RANDOM} random and {FUZZ_MUTATED} mutated inputs through all {len(CODECS)} decoders "
          f"({total} decodes); random: {random_counts}; mutated: {dict(counts)}; "
          f"single-bit flips: {dict(flips)}")  # fmt: skip
    record_property("fuzzed_frames", FUZZ_RANDOM + FUZZ_MUTATED)
    assert sum(counts.values()) == len(CODECS) * FUZZ_MUTATED
    assert sum(random_counts.values()) == len(CODECS) * FUZZ_RANDOM
    assert all(counts[r] + random_counts.get(r, 0) > 0 for r in hp.REASONS[:5])  # every decoder reason is reached
    assert all(counts[r] > 0 for r in ("size", "magic", "version", "crc"))  # unsealed mutations never reach "value"
    assert flips["single"] > FUZZ_MUTATED // 10 and flips["crc"] + flips["header"] == flips["single"]
    # The doc's field rules were exercised both ways: resealed corruptions it refuses by value, and some it accepts.
    assert counts["value"] + random_counts["value"] > 10_000 and 0 < flips["resealed_decoded"] < flips["resealed"], (
        dict(counts),
        flips,
    )


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=256))
def test_any_bytes_give_a_frame_or_a_protocol_error(data: bytes) -> None:
    _feed(data, collections.Counter())


@settings(max_examples=2000, deadline=None)
@given(st.one_of(states.map(hp.encode_state), commands.map(hp.encode_command), hellos.map(dc.encode_hello),
                 configs().map(dc.encode_config)),
       st.lists(st.tuples(st.integers(0, 127), st.integers(0, 255)), min_size=1, max_size=6),
       st.booleans())  # fmt: skip
@pytest.mark.slow
def test_mutated_valid_frames_give_a_frame_or_a_protocol_error(raw: bytes, edits, resealed: bool) -> None:
    """Valid-looking frames: bytes overwritten, resealed or not (so the field checks see them too)."""
    b = bytearray(raw)
    for i, v in edits:
        b[i % len(b)] = v
    data = reseal(b) if resealed else bytes(b)
    decoded = _feed(data, collections.Counter())
    if not resealed and any(decoded):
        assert data == raw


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


def test_host_watchdog_timeout_is_max_of_3_periods_and_10_ms() -> None:
    assert hp.host_state_timeout(0.001) == 0.010
    assert hp.host_state_timeout(0.002) == 0.010
    assert hp.host_state_timeout(0.004) == pytest.approx(0.012)
    assert hp.host_state_timeout(1e-5) == 0.010
    assert hp.host_state_timeout(hp.HEARTBEAT_INTERVAL) == pytest.approx(0.030)
    assert hp.HEARTBEAT_INTERVAL < hp.DEVICE_COMMAND_TIMEOUT / 1.5  # a lost heartbeat does not trip the device
    for bad in (0.0, -1.0, math.nan, math.inf, "1", True):
        with pytest.raises(ProtocolError):
            hp.host_state_timeout(bad)  # type: ignore[arg-type]


# -- the channel mapping and the limits (DeviceConfig) -----------------------------------------

DEG = math.radians
SWAPPED = dc.DeviceConfig.from_formulation(
    5, "lockstep", 1000.0, (DEG(90), DEG(0)), (DEG(270), DEG(120)), (100.0, 80.0),
    joint_order=("knee", "hip"), signs=(-1, 1), offsets=(DEG(180), 0.0),
)  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(configs(), st.tuples(angles, angles))
def test_mapping_to_device_and_back_is_the_identity(config: dc.DeviceConfig, x) -> None:
    for offset in (True, False):
        back = config.to_formulation(config.to_device(x, offset), offset)
        assert back == pytest.approx(x, abs=1e-12)


def test_mapping_follows_the_documented_formula() -> None:
    # channel 0 carries the knee with sign -1 and offset 180 deg; channel 1 the hip as it is
    q_dev = (DEG(150), DEG(170))
    assert SWAPPED.to_formulation(q_dev) == pytest.approx((DEG(170), -DEG(150) + DEG(180)))
    assert SWAPPED.to_formulation((2.0, 3.0), offset=False) == (3.0, -2.0)  # torques and rates: no offset
    assert SWAPPED.to_device((3.0, -2.0), offset=False) == (2.0, 3.0)
    assert SWAPPED.channels == (1, 0)


def test_limits_travel_in_the_device_frame_and_convert_back() -> None:
    # knee 0..120 deg under q_dev = 180 deg - q: 60..180 deg on channel 0; hip unchanged on channel 1
    assert SWAPPED.q_min == pytest.approx((DEG(60), DEG(90))) and SWAPPED.q_max == pytest.approx((DEG(180), DEG(270)))
    assert SWAPPED.torque_limit == (80.0, 100.0)
    q_min, q_max, tl = SWAPPED.formulation_limits()
    assert q_min == pytest.approx((DEG(90), 0.0), abs=1e-12) and q_max == pytest.approx((DEG(270), DEG(120)))
    assert tl == (100.0, 80.0)
    assert dc.decode_config(dc.encode_config(SWAPPED)).formulation_limits() == (q_min, q_max, tl)


def test_check_limits_names_the_joint_and_the_values() -> None:
    ok = ((DEG(90), 0.0), (DEG(270), DEG(120)), (100.0, 80.0))
    assert SWAPPED.check_limits(*ok) == ""
    assert SWAPPED.check_limits((DEG(100), DEG(5)), (DEG(200), DEG(100)), (50.0, 50.0)) == ""
    msg = SWAPPED.check_limits((DEG(85), 0.0), ok[1], ok[2])
    assert msg.startswith("hip") and "85.0" in msg and "90.0" in msg
    msg = SWAPPED.check_limits(ok[0], (DEG(270), DEG(125)), ok[2])
    assert msg.startswith("knee") and "125.0" in msg and "120.0" in msg
    msg = SWAPPED.check_limits(*ok[:2], (100.0, 90.0))
    assert msg.startswith("knee") and "90.0 N·m" in msg and "80.0 N·m" in msg
    assert "finite" in SWAPPED.check_limits((math.nan, 0.0), *ok[1:])


@pytest.mark.parametrize(
    "change",
    [{"mode": "fast"}, {"rate_hz": 0.0}, {"joint_order": ("hip", "hip")}, {"signs": (1, 0)}, {"signs": (True, 1)},
     {"offsets": (math.nan, 0.0)}, {"q_min": (5.0, 0.0)}, {"torque_limit": (0.0, 1.0)}, {"session_id": 0},
     {"state_gap": -1e-6}, {"state_gap": 0.500001}, {"state_gap": math.nan}, {"command_timeout": 0.019999},
     {"command_timeout": 1.000001}, {"command_timeout": math.inf}],
)  # fmt: skip
def test_bad_config_field_raises(change) -> None:
    with pytest.raises(ProtocolError) as e:
        dataclasses.replace(EXAMPLE_CONFIG, **change)
    assert e.value.reason == "value"


def test_new_session_ids_are_random_and_non_zero() -> None:
    ids = {dc.new_session_id() for _ in range(1000)}
    assert len(ids) > 990 and 0 not in ids and all(0 < i < M32 for i in ids)


def test_bit_names() -> None:
    assert hp.bit_names(hp.STATUS_ENABLED | hp.STATUS_CALIBRATED, hp.STATUS_NAMES) == ["ENABLED", "CALIBRATED"]
    assert hp.bit_names(hp.FAULT_MASK, hp.FAULT_NAMES)[-1] == "COMMAND_TIMEOUT"
    assert hp.bit_names(0, hp.FAULT_NAMES) == []


@pytest.mark.parametrize(
    ("frame", "expected"),
    [
        ((7, 11, 1001), None),  # the next frame of the session
        ((8, 11, 1001), "session"),
        ((7, 10, 1001), "duplicate"),
        ((7, 9, 1001), "out_of_order"),
        ((7, 11, 1000), "old_timestamp"),
        ((7, 0, 1001), "out_of_order"),  # 0 is 2**32 - 10 ahead of 10 modulo 2**32: older
    ],
)
def test_reject_reason_is_the_receivers_rule_in_order(frame, expected):
    """Session, then duplicate, then order, then timestamp, as both ends check them."""
    session, seq, t_us = frame
    assert hp.reject_reason(session, seq, t_us, expected_session=7, last_seq=10, last_time_us=1000) == expected
    assert hp.reject_reason(session, seq, t_us, expected_session=7, last_seq=None, last_time_us=None) == (
        "session" if session != 7 else None
    ), "before any baseline only the session is checked"


def test_a_command_stamped_at_host_time_zero_is_refused_by_the_decoder() -> None:
    """The table gives a command's host_time_us as > 0 (0 is the state frame's echo for "none yet"); a
    well-sealed frame with 0 there decoded. Now it is a "value" rejection, for commands and heartbeats."""
    for frame in (EXAMPLE_COMMAND, hp.heartbeat_frame(SESSION, 78, 1_000_010_123)):
        data = bytearray(hp.encode_command(frame))
        data[16:24] = bytes(8)
        with pytest.raises(ProtocolError) as e:
            hp.decode_command(reseal(data))
        assert e.value.reason == "value" and "host_time_us must be > 0" in str(e.value)
        data[16:24] = (1).to_bytes(8, "little")
        assert hp.decode_command(reseal(data)).host_time_us == 1
