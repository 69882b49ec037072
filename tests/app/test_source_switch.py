"""Switching the dashboard's source (``exoffc_app.logic.source_switch``), with a fake loop status and restart.

Address validation names the field; switching is the holder's, never while armed on hardware, and
a failed connect leaves the session on its previous source.
"""

from __future__ import annotations

import dataclasses

import pytest
from stand_ins import edit, fake_status

from exoffc_app.logic.session import Session
from exoffc_app.logic.source_switch import HARDWARE, SIMULATED, SourceSwitch, parse_address
from exoffc_app.views.status_text import source_markdown
from exoffc_core.errors import InvalidParameter
from exoffc_core.hardware.link import LinkError
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.status import LoopStatus

SIM_STATUS = fake_status()
HW_STATUS = fake_status(source="hardware", armed=False)


# -- address --------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, expected", [("127.0.0.1:9000", "127.0.0.1:9000"), (" localhost:1 ", "localhost:1"),
                                            ("exo-7.lab.local:65535", "exo-7.lab.local:65535"),
                                            ("10.0.0.2:0080", "10.0.0.2:80")])  # fmt: skip
def test_a_valid_address_is_normalized(text: str, expected: str) -> None:
    assert parse_address(text) == expected


@pytest.mark.parametrize("text, field", [("127.0.0.1", "host:port"), (":9000", "host"), ("bad host:9000", "host"),
                                         ("-x:9000", "host"), ("::1:9000", "host"), ("127.0.0.1:0", "port"),
                                         ("127.0.0.1:65536", "port"), ("127.0.0.1:-5", "port"),
                                         ("127.0.0.1:9k", "port"), ("", "host:port")])  # fmt: skip
def test_an_invalid_address_raises_naming_the_field(text: str, field: str) -> None:
    with pytest.raises(InvalidParameter) as err:
        parse_address(text)
    message = str(err.value)
    assert message.startswith("Device address [host:port]: ")
    assert (f"{field} must be" if field != "host:port" else "expected host:port") in message


def test_the_port_message_names_the_port_and_the_range() -> None:
    with pytest.raises(InvalidParameter, match=r"port must be a whole number in 1–65535, got '70000'"):
        parse_address("127.0.0.1:70000")
    with pytest.raises(InvalidParameter, match=r"host must be an IPv4 address or a host name, got 'a b'"):
        parse_address("a b:9000")


# -- switching rules ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class FakeConfig:
    hardware: str | None = None
    rate_hz: float = 1000.0


class FakeClient:
    def __init__(self, status: LoopStatus) -> None:
        self.status = status

    def query(self, name: str, *args, timeout: float = 5.0) -> object:
        return self.status

    def submit(self, command, timeout: float = 5.0) -> C.CommandResult:
        return C.CommandResult(True)


class Rebuilds:
    """A restart that records its configs and fails with ``error`` when set."""

    def __init__(self) -> None:
        self.config: FakeConfig = FakeConfig()
        self.calls: list[FakeConfig] = []
        self.error: Exception | None = None

    def __call__(self, config: FakeConfig) -> None:
        self.calls.append(config)
        if self.error is not None:
            raise self.error
        self.config = config


@pytest.fixture
def rig():
    session = Session(FakeClient(SIM_STATUS))  # type: ignore[arg-type]
    session.connect(1)
    session.connect(2)
    restart = Rebuilds()
    return session, restart, SourceSwitch(session, lambda: restart.config, restart)  # type: ignore[arg-type]


def test_the_holder_connects_to_hardware_through_a_rebuild(rig) -> None:
    _, restart, switch = rig
    out = switch.switch(1, HARDWARE, " 127.0.0.1:9000 ")
    assert out.ok, out.message
    assert restart.calls == [FakeConfig(hardware="127.0.0.1:9000")]
    assert "udp://127.0.0.1:9000" in out.message and "Arm" in out.message
    assert switch.describe() == "hardware at udp://127.0.0.1:9000"
    out = switch.switch(1, SIMULATED, "ignored: not an address")
    assert out.ok and restart.calls[-1] == FakeConfig(hardware=None)
    assert switch.describe() == "the simulated leg"


def test_a_viewer_cannot_switch(rig) -> None:
    _, restart, switch = rig
    out = switch.switch(2, HARDWARE, "127.0.0.1:9000")
    assert not out.ok and "read-only" in out.message
    assert restart.calls == []


def test_an_invalid_address_is_refused_before_any_rebuild(rig) -> None:
    _, restart, switch = rig
    out = switch.switch(1, HARDWARE, "127.0.0.1:99999")
    assert not out.ok and out.message.startswith("Device address [host:port]: port")
    assert restart.calls == [] and switch.last is None
    assert not switch.switch(1, "Bluetooth", "").ok


def test_armed_on_hardware_the_source_cannot_change_until_disarmed(rig) -> None:
    session, restart, switch = rig
    session.status = edit(HW_STATUS, armed=True)
    assert session.armed_on_hardware
    out = switch.switch(1, SIMULATED)
    assert not out.ok and "Disarm first" in out.message
    assert restart.calls == []
    session.status = edit(session.status, armed=False)
    assert switch.switch(1, SIMULATED).ok
    # Armed on the simulated leg a switch is allowed (the new session starts disarmed).
    session.status = edit(SIM_STATUS, armed=True)
    assert switch.check(1).ok


def test_a_failed_connect_is_reported_and_keeps_the_previous_source(rig) -> None:
    session, restart, switch = rig
    restart.error = LinkError("no state frame from udp://127.0.0.1:9 within 1.0 s")
    out = switch.switch(1, HARDWARE, "127.0.0.1:9")
    assert not out.ok
    assert out.message == ("could not connect to udp://127.0.0.1:9: "
                           "no state frame from udp://127.0.0.1:9 within 1.0 s. "
                           "Still on the simulated leg.")  # fmt: skip
    assert restart.config == FakeConfig() and switch.last == out
    shown = source_markdown(session.status, switch)
    assert "Connect failed" in shown and "within 1.0 s" in shown
    restart.error = None
    assert switch.switch(1, HARDWARE, "127.0.0.1:9000").ok  # usable afterwards


def test_no_configuration_no_switch(rig) -> None:
    session, _, _ = rig
    switch = SourceSwitch(session, lambda: None, lambda c: None)  # type: ignore[arg-type]
    out = switch.switch(1, SIMULATED)
    assert not out.ok and "cannot rebuild" in out.message


def test_session_armed_on_hardware_reads_the_source() -> None:
    session = Session(FakeClient(SIM_STATUS))  # type: ignore[arg-type]
    assert not session.armed_on_hardware
    session.status = edit(session.status, source="hardware")
    assert session.armed_on_hardware
