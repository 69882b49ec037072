"""The dashboard session (``exoffc_app.logic.session``) against a real control loop running at 1 kHz on its own thread.

Who holds control, read-only viewers, STOP from anyone, edits reaching the loop and refused edits
changing nothing. Nothing here asserts a timing: polls have generous deadlines only so that a
broken loop fails the test instead of hanging it.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from stand_ins import edit

from exoffc_app.logic.session import Session
from exoffc_app.logic.settings import BY_KEY
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop
from exoffc_core.runtime.telemetry import FLAG_DISARMED, FLAG_FAULT, FLAG_PAUSED, FLAG_STOP, column

WAIT = 10.0
"""Deadline [s] for anything the loop should do within a few ticks (a hang guard, not a timing)."""
_normative = GaitPath.normative


@functools.cache
def _cached_normative(*args, **kw) -> GaitPath:
    return _normative(*args, **kw)


def wait_for(condition: Callable[[], object], what: str, timeout: float = WAIT) -> object:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.005)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture
def client(monkeypatch) -> Iterator[InThreadClient]:
    """A real loop on a thread (the reference path, immutable and slow to build, shared between tests)."""
    monkeypatch.setattr(GaitPath, "normative", staticmethod(_cached_normative))
    c = InThreadClient(build_loop(LoopConfig(history_seconds=2.0)))
    try:
        wait_for(c.latest, "the first tick")
        yield c
    finally:
        c.close()
        assert not c.loop.running


@pytest.fixture
def session(client) -> Session:
    """Browsers 1 then 2 connected."""
    s = Session(client)
    s.connect(1)
    s.connect(2)
    return s


def loop_status(client: InThreadClient) -> dict:
    return client.query("status")  # type: ignore[return-value]


# -- who holds control --------------------------------------------------------------------------
def test_first_to_connect_holds_control_the_second_is_read_only(session: Session) -> None:
    assert session.holder == 1
    assert session.clients == [1, 2]
    assert session.can_edit(1) and not session.can_edit(2)
    assert len(session.transfers) == 1
    t = session.transfers[0]
    assert (t.previous, t.holder, t.how) == (None, 1, "first to connect")


def test_a_viewers_edit_is_refused_and_the_loop_keeps_its_value(client, session: Session) -> None:
    before = loop_status(client).gains
    out = session.edit(2, "D_t", 2.5)
    assert not out.ok and "read-only" in out.message
    assert loop_status(client).gains == before
    assert session.display("D_t") == pytest.approx(5.0)
    out = session.act(2, "pause")
    assert not out.ok and "read-only" in out.message
    assert loop_status(client).paused is False


def test_take_control_transfers_and_is_logged(client, session: Session) -> None:
    out = session.take_control(2)
    assert out.ok
    assert session.holder == 2 and session.can_edit(2) and not session.can_edit(1)
    t = session.transfers[-1]
    assert (t.previous, t.holder, t.how) == (1, 2, "taken")
    assert session.take_control(2).ok and len(session.transfers) == 2  # already held: no new transfer
    # The former holder is now the viewer.
    before = loop_status(client).gains
    assert not session.edit(1, "D_t", 2.0).ok
    assert loop_status(client).gains == before


def test_release_and_disconnect(session: Session) -> None:
    assert not session.release(2).ok  # not the holder
    session.disconnect(2)  # a viewer leaving changes nothing
    assert session.holder == 1 and session.clients == [1]
    session.disconnect(1)
    assert session.holder is None and session.clients == []
    t = session.transfers[-1]
    assert (t.previous, t.holder, t.how) == (1, None, "holder disconnected")
    assert not session.can_edit(1)
    session.connect(3)  # the next to connect, with nobody holding, takes control
    assert session.holder == 3 and session.transfers[-1].how == "first to connect"
    assert session.release(3).ok and session.holder is None
    assert session.transfers[-1].how == "released"


def test_armed_on_hardware_control_passes_only_on_release(session: Session) -> None:
    """While armed on hardware a viewer cannot take control; after the holder releases, they can."""
    n = len(session.transfers)
    session.status = edit(session.status, source="hardware", armed=True)
    assert session.armed_on_hardware
    out = session.take_control(2)
    assert not out.ok and "armed on hardware" in out.message
    assert session.holder == 1 and len(session.transfers) == n
    # Simulation-only settings are refused on hardware, before anything is sent.
    out = session.edit(1, "speed", 2.0)
    assert not out.ok and "simulated leg only" in out.message
    assert session.release(1).ok
    assert session.take_control(2).ok and session.holder == 2
    # Disarmed hardware: control passes freely again.
    session.status = edit(session.status, source="hardware", armed=False)
    assert not session.armed_on_hardware
    assert session.take_control(1).ok and session.holder == 1


# -- STOP ---------------------------------------------------------------------------------------
def test_stop_from_a_viewer_latches_and_zeroes_the_torque(client, session: Session) -> None:
    out = session.stop(2)
    assert out.ok, out.message
    st = loop_status(client)
    assert st.stop_latched is True and st.fault == "STOP pressed by client-2" and st.armed is False
    assert session.status.stop_latched is True  # the session re-read the status
    first = wait_for(lambda: (t := client.latest()) is not None and t.flag(FLAG_STOP) and t, "a STOP tick")
    wait_for(lambda: client.latest().tick >= first.tick + 20, "20 more ticks")
    rows = client.history()
    after = rows[column(rows, "tick") >= first.tick]
    assert len(after) >= 20
    flags = column(after, "flags").astype(np.int64)
    assert np.all(flags & FLAG_STOP) and np.all(flags & FLAG_FAULT) and np.all(flags & FLAG_DISARMED)
    np.testing.assert_array_equal(column(after, "tau"), 0.0)
    # The holder is unchanged: STOP is not a control transfer.
    assert session.holder == 1


def test_stop_from_the_server_names_the_server(client, session: Session) -> None:
    assert session.stop(None).ok
    assert loop_status(client).fault == "STOP pressed by server"


def test_reset_fault_then_arm_restores_the_torque(client, session: Session) -> None:
    assert session.stop(2).ok
    out = session.act(1, "arm")
    assert not out.ok and "fault" in out.message  # Arm is refused while STOP holds
    assert session.act(1, "reset_fault").ok
    st = loop_status(client)
    assert st.fault is None and st.stop_latched is False and st.armed is False  # no automatic restart
    assert session.act(1, "arm").ok
    assert loop_status(client).armed is True and session.status.armed is True
    t = wait_for(lambda: (t := client.latest()) and not t.flag(FLAG_DISARMED) and not t.flag(FLAG_FAULT) and t,
                 "an armed tick")  # fmt: skip
    assert not t.flag(FLAG_STOP)


# -- edits --------------------------------------------------------------------------------------
def test_holders_edit_reaches_the_loop(client, session: Session) -> None:
    rev = session.revision
    out = session.edit(1, "D_t", 2.5)
    assert out.ok, out.message
    assert loop_status(client).gains.tunnel_half_width == pytest.approx(0.025, rel=1e-12)
    assert session.display("D_t") == pytest.approx(2.5, rel=1e-12)
    assert session.revision > rev
    # The field in use ramps to it (telemetry D_t is the effective one).
    wait_for(lambda: abs(client.latest().tunnel_half_width - 0.025) < 1e-12, "the tunnel to reach 2.5 cm")


def test_invalid_edit_is_refused_and_changes_nothing(client, session: Session) -> None:
    before, rev = loop_status(client), session.revision
    for key, value, names in (("D_t", -1, "tunnel_half_width"), ("n", 2, "normal_exponent"),
                              ("assistance", 150, "Field assistance level"), ("K_dn", 2000, "K_dn"),
                              ("D_t", "abc", "must be a number")):  # fmt: skip
        out = session.edit(1, key, value)
        assert not out.ok
        assert out.message.startswith(BY_KEY[key].label + ": "), out.message
        assert names in out.message
    after = loop_status(client)
    for k in ("gains", "assistance", "compensation", "mode", "paused", "armed", "patient"):
        assert getattr(after, k) == getattr(before, k), k
    assert session.revision == rev
    assert not session.edit(1, "no_such_setting", 1).ok


def test_adaptation_scale_edit_updates_the_session_values(client, session: Session) -> None:
    P0 = np.asarray(session.local["base_P"])
    assert session.edit(1, "P_factor_2", 3.0).ok
    assert session.edit(1, "P_scale", 2.0).ok
    assert session.display("P_scale") == 2.0 and session.display("P_factor_2") == 3.0
    d = np.ones(8)
    d[1] = 3.0
    P = np.asarray(loop_status(client).gains.adaptation.gain)
    np.testing.assert_allclose(P, 2.0 * np.sqrt(np.outer(d, d)) * P0, rtol=1e-12)
    # A refused factor leaves the session's factors as they were.
    assert not session.edit(1, "P_factor_2", -1.0).ok
    assert session.display("P_factor_2") == 3.0


# -- actions ------------------------------------------------------------------------------------
def test_pause_and_start_toggle_paused(client, session: Session) -> None:
    assert session.act(1, "pause").ok
    assert session.status.paused is True and loop_status(client).paused is True
    wait_for(lambda: client.latest().flag(FLAG_PAUSED), "a paused tick")
    assert session.act(1, "start").ok
    assert session.status.paused is False and loop_status(client).paused is False
    wait_for(lambda: not client.latest().flag(FLAG_PAUSED), "a running tick")


def test_other_actions(client, session: Session) -> None:
    assert session.act(1, "reset_adaptation").ok
    assert session.act(1, "reset_pose").ok
    assert session.act(1, "push", force=40.0, direction_deg=90.0, duration=0.1).ok
    out = session.act(1, "push", force=600.0, direction_deg=90.0)  # above the 500 N limit of a push
    assert not out.ok and "force" in out.message
    out = session.act(1, "warp")
    assert not out.ok and "unknown action" in out.message
    assert session.act(1, "disarm").ok and loop_status(client).armed is False
    assert session.act(1, "arm").ok and loop_status(client).armed is True
