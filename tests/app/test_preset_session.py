"""Presets in the dashboard (``logic.preset_session``) against a real control loop running at 1 kHz on its own thread.

Save (holder only) writes the live gains, levels and the current â with its context; save-as never
overwrites; ``differences`` lists only the settings that differ; load ramps gains in while running,
applies â and the patient on a pause, and rebuilds the session (the restart callback) for another
leg; a learned â from another context is offered, not used, unless asked for; delete and revert.
Nothing here asserts a timing: polls have generous deadlines only so that a broken loop fails the
test instead of hanging it.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from exoffc_app.logic.goal_state import GoalState
from exoffc_app.logic.preset_session import PresetSession
from exoffc_app.logic.session import Session
from exoffc_core.control.gains import FieldGains
from exoffc_core.errors import ExoffcError
from exoffc_core.presets.apply import learned_now, loop_config, warm_start
from exoffc_core.presets.schema import (
    path_hash,
)
from exoffc_core.presets.session_goal import SessionGoal
from exoffc_core.presets.store import PresetStore
from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop
from exoffc_core.runtime.telemetry import FLAG_FROZEN, FLAG_PAUSED

SHIPPED = Path(__file__).resolve().parents[2] / "presets"
WAIT = 10.0
"""Deadline [s] for anything the loop should do within a few ticks or a ramp (a hang guard, not a timing)."""


def wait_for(condition: Callable[[], object], what: str, timeout: float = WAIT) -> object:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.005)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@dataclasses.dataclass
class Rig:
    """A dashboard session on the "default" preset: browsers 1 (holds control) and 2 (watches)."""

    store: PresetStore
    session: Session
    presets: PresetSession
    restarts: list[LoopConfig]
    clients: list[InThreadClient]
    goal: GoalState | None = None
    swap: bool = False
    """When True the restart callback really rebuilds the session (as ``exoffc_app.server.Dashboard.restart``)."""

    @property
    def client(self) -> InThreadClient:
        return self.session.client  # type: ignore[return-value]

    def restart(self, config: LoopConfig) -> None:
        self.restarts.append(config)
        if not self.swap:
            return
        new = InThreadClient(build_loop(config))
        self.clients.append(new)
        old, self.session.client = self.session.client, new
        self.session.refresh()
        old.close()  # type: ignore[attr-defined]


@pytest.fixture
def store(tmp_path: Path) -> PresetStore:
    for f in SHIPPED.glob("*.json"):
        shutil.copy(f, tmp_path / f.name)
    return PresetStore(tmp_path)


@pytest.fixture
def rig(store: PresetStore) -> Iterator[Rig]:
    preset = store.load("default")
    client = InThreadClient(build_loop(loop_config(preset)[0]))
    r: Rig | None = None
    try:
        wait_for(client.latest, "the first tick")
        session = Session(client)
        session.connect(1)
        session.connect(2)
        r = Rig(store, session, None, [], [client])  # type: ignore[arg-type]
        r.goal = GoalState(session, preset.session_goal)
        r.presets = PresetSession(session, store, "default", preset, r.restart, r.goal)
        yield r
    finally:
        for c in r.clients if r is not None else [client]:
            c.close()
            assert not c.loop.running


# -- helpers ------------------------------------------------------------------------------------
def status(rig: Rig) -> dict:
    return rig.client.query("status")  # type: ignore[return-value]


def tunnel(rig: Rig) -> float:
    return status(rig).gains.tunnel_half_width


def set_d_t(rig: Rig, cm: float) -> None:
    """Edit D_t as the holder and wait until the session's status shows it."""
    out = rig.session.edit(1, "D_t", cm)
    assert out.ok, out.message

    def shown() -> bool:
        rig.session.refresh()
        return abs(rig.session.status.gains.tunnel_half_width - cm / 100.0) < 1e-12

    wait_for(shown, f"the status to show D_t = {cm} cm")


def learn_then_freeze(rig: Rig) -> np.ndarray:
    """Let â move away from zero, then freeze it; returns the frozen â."""
    wait_for(lambda: (t := rig.client.latest()) is not None and np.any(t.a_hat != 0.0), "â to move")
    assert rig.session.edit(1, "freeze", True).ok
    wait_for(lambda: rig.client.latest().flag(FLAG_FROZEN), "a frozen tick")
    return rig.client.loop.controller.a_hat


def pause(rig: Rig) -> None:
    assert rig.session.act(1, "pause").ok
    wait_for(lambda: rig.client.latest().flag(FLAG_PAUSED), "a paused tick")


def inside_box(preset) -> np.ndarray:
    """A non-zero â well inside the adaptation box of ``preset``'s gains."""
    return 0.25 * np.asarray(preset.gains.adaptation.upper_bound)


# -- save -----------------------------------------------------------------------------------------
def test_save_by_a_viewer_is_refused_and_writes_nothing(rig: Rig) -> None:
    file = rig.store.path_of("default")
    before = file.read_bytes()
    out = rig.presets.save(2)
    assert not out.ok and "read-only" in out.message
    out = rig.presets.save(2, "viewer-copy", as_new=True)
    assert not out.ok and "read-only" in out.message
    assert file.read_bytes() == before
    assert rig.store.history("default") == []
    assert "viewer-copy" not in rig.store.names()
    assert rig.presets.revision == 0


def test_save_by_the_holder_writes_the_live_settings_and_the_learned_estimate(rig: Rig) -> None:
    set_d_t(rig, 3.0)
    a_frozen = learn_then_freeze(rig)
    assert np.any(a_frozen != 0.0)
    out = rig.presets.save(1)
    assert out.ok, out.message
    assert out.message == "saved as 'default'"
    latest = rig.client.latest()
    written = PresetStore(rig.store.directory).load("default")  # what is on disk, read afresh
    raw = json.loads(rig.store.path_of("default").read_text())
    assert raw["gains"]["tunnel_half_width"] == pytest.approx(0.03, rel=1e-12)
    # The live gains and levels.
    st = status(rig)
    assert written.gains == FieldGains.model_validate(st.gains)
    assert written.gains.tunnel_half_width == pytest.approx(0.03, rel=1e-12)
    assert written.assistance == st.assistance == 1.0
    assert written.compensation == st.compensation == 1.0
    # The learned block: the loop's current (frozen) â, the session's lengths and path.
    learned = written.learned
    assert learned is not None
    assert len(learned.a_hat) == 8
    np.testing.assert_allclose(learned.a_hat, a_frozen, rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(learned.a_hat, latest.a_hat, rtol=1e-12, atol=0.0)
    assert learned.thigh_length == pytest.approx(st.path.l1_m, abs=1e-12)
    assert learned.shank_length == pytest.approx(st.path.l2_m, abs=1e-12)
    assert learned.path_hash == path_hash(rig.client.loop.controller.path)
    assert learned.path_id == written.path.path_id
    assert learned.gains == written.gains
    assert learned.learning_time_s > 0.0
    assert 0.0 <= learned.final_rms_d_m <= 1.0
    # It applies where it was learned.
    assert warm_start(written).problems == ()
    # The session now holds what was written.
    assert rig.presets.name == "default" and rig.presets.saved == written
    assert rig.presets.revision == 1
    # The history names the browser.
    entry = rig.store.history("default")[-1]
    assert entry["who"] == "client-1"
    changes = {c["field"]: (c["old"], c["new"]) for c in entry["changes"]}
    assert changes["gains.tunnel_half_width"] == (pytest.approx(0.05), pytest.approx(0.03))
    assert "learned" in changes and changes["learned"][0] is None
    assert not any(f == "modified" for f in changes)


def test_save_as_an_existing_name_is_refused(rig: Rig) -> None:
    file = rig.store.path_of("example-patient-a")
    before = file.read_bytes()
    out = rig.presets.save(1, "example-patient-a", as_new=True)
    assert not out.ok and "exists already" in out.message
    assert file.read_bytes() == before
    assert rig.store.history("example-patient-a") == []
    assert rig.presets.name == "default" and rig.presets.revision == 0


def test_save_as_a_new_name_creates_it_and_makes_it_the_loaded_one(rig: Rig) -> None:
    set_d_t(rig, 3.0)
    names = set(rig.store.names())
    out = rig.presets.save(1, "patient-7", as_new=True)
    assert out.ok, out.message
    assert set(rig.store.names()) == names | {"patient-7"}
    assert rig.presets.name == "patient-7"
    new = rig.store.load("patient-7")
    assert rig.presets.saved == new
    assert new.gains.tunnel_half_width == pytest.approx(0.03, rel=1e-12)
    assert new.learned is not None and len(new.learned.a_hat) == 8
    assert [e["changes"] for e in rig.store.history("patient-7")] == [
        [{"field": "(created)", "old": None, "new": "patient-7"}]
    ]
    assert rig.store.history("patient-7")[0]["who"] == "client-1"
    # The preset it came from is untouched.
    assert rig.store.load("default").gains.tunnel_half_width == pytest.approx(0.05)
    assert rig.store.history("default") == []
    # Saving now (no name) goes to the new preset.
    assert rig.presets.save(1).ok
    assert len(rig.store.history("patient-7")) == 2 and rig.store.history("default") == []


def test_save_as_a_new_name_gets_a_creation_time_of_now(rig: Rig) -> None:
    before = dt.datetime.now(dt.UTC).replace(microsecond=0)
    assert rig.presets.save(1, "patient-8", as_new=True).ok
    new = rig.store.load("patient-8")
    assert new.created >= before
    assert new.created == new.modified


# -- differences ----------------------------------------------------------------------------------
def test_differences_empty_after_load_and_save_and_list_an_edit(rig: Rig) -> None:
    assert rig.presets.differences() == []  # right after the start from "default"
    set_d_t(rig, 3.0)
    assert rig.presets.differences() == [("gains.tunnel_half_width", 0.05, 0.03)]
    assert rig.presets.save(1).ok
    assert rig.presets.differences() == []  # right after the save
    # â keeps changing while learning (and modified is newer): neither counts as a difference.
    a_saved = np.asarray(rig.presets.saved.learned.a_hat)
    wait_for(lambda: np.any(rig.client.latest().a_hat != a_saved), "â to move on after the save")
    rig.session.refresh()
    assert rig.presets.differences() == []
    set_d_t(rig, 4.0)
    diffs = rig.presets.differences()
    assert diffs == [("gains.tunnel_half_width", 0.03, 0.04)]
    assert not any(f.startswith(("learned", "modified", "created")) for f, _, _ in diffs)
    # Right after a load.
    out = rig.presets.load(1, "default")
    assert out.ok, out.message
    assert rig.presets.differences() == []


# -- load: the same leg and path ------------------------------------------------------------------
def test_load_while_running_ramps_the_gains_in_and_leaves_the_learned_estimate_for_a_pause(rig: Rig) -> None:
    a_stored = learn_then_freeze(rig)
    set_d_t(rig, 3.0)
    assert rig.presets.save(1, "copy", as_new=True).ok  # a copy with other gains and a learned â
    copy = rig.store.load("copy")
    np.testing.assert_allclose(copy.learned.a_hat, a_stored, rtol=1e-12, atol=0.0)
    # Back to "default" (no learned â: no note), and â back to zero (still frozen).
    out = rig.presets.load(1, "default")
    assert out.ok and out.message == "loaded 'default' (gains and levels ramp over 1 s)", out.message
    assert tunnel(rig) == pytest.approx(0.05)
    assert rig.session.act(1, "reset_adaptation").ok
    wait_for(lambda: np.all(rig.client.latest().a_hat == 0.0), "â = 0")
    # Load the copy while the leg walks.
    assert status(rig).paused is False
    out = rig.presets.load(1, "copy")
    assert out.ok, out.message
    assert "load on a pause" in out.message
    assert rig.restarts == []
    assert rig.presets.name == "copy" and rig.presets.saved == copy
    assert tunnel(rig) == pytest.approx(0.03, rel=1e-12)
    assert rig.session.status.gains == status(rig).gains  # the session re-read the status
    wait_for(lambda: abs(rig.client.latest().tunnel_half_width - 0.03) < 1e-12, "D_t to ramp to 3 cm")
    np.testing.assert_array_equal(rig.client.loop.controller.a_hat, np.zeros(8))  # â unchanged
    assert rig.presets.differences() == []
    # Paused, the same load applies the stored â.
    pause(rig)
    out = rig.presets.load(1, "copy")
    assert out.ok, out.message
    assert "pause" not in out.message
    np.testing.assert_allclose(rig.client.loop.controller.a_hat, a_stored, rtol=1e-12, atol=0.0)
    assert rig.restarts == []


def test_load_by_a_viewer_is_refused(rig: Rig) -> None:
    out = rig.presets.load(2, "example-patient-a")
    assert not out.ok and "read-only" in out.message
    assert rig.presets.name == "default" and rig.restarts == []


def test_a_preset_failing_the_sampled_check_is_refused_with_a_reason(rig: Rig) -> None:
    before = status(rig).gains
    out = rig.presets.load(1, "paper-fig6")
    assert not out.ok
    assert "paper" in out.message and "continuous" in out.message and "sampled" in out.message
    assert status(rig).gains == before
    assert rig.presets.name == "default" and rig.presets.revision == 0 and rig.restarts == []
    pause(rig)  # paused too: the check comes first
    out = rig.presets.load(1, "paper-fig6")
    assert not out.ok and "continuous" in out.message
    assert rig.restarts == [] and rig.presets.name == "default"


def test_load_of_a_missing_preset_is_refused(rig: Rig) -> None:
    out = rig.presets.load(1, "no-such-preset")
    assert not out.ok and "no preset 'no-such-preset'" in out.message
    out = rig.presets.load(1, "../default")
    assert not out.ok and "not allowed" in out.message
    assert rig.presets.name == "default"


# -- load: another leg --------------------------------------------------------------------------
def test_load_of_another_leg_needs_a_pause_then_restarts_the_session(rig: Rig) -> None:
    b = rig.store.load("example-patient-b")
    before = status(rig).gains
    out = rig.presets.load(1, "example-patient-b")
    assert not out.ok and "pause first" in out.message
    assert rig.restarts == [] and rig.presets.name == "default"
    assert status(rig).gains == before
    pause(rig)
    out = rig.presets.load(1, "example-patient-b")
    assert out.ok, out.message
    assert "session rebuilt" in out.message
    assert len(rig.restarts) == 1
    config = rig.restarts[0]
    assert isinstance(config, LoopConfig)
    assert config.patient == b.simulated_patient
    assert config.start_paused is True
    assert config.gains == b.gains
    assert config.path == b.path
    assert config.torque_limit == min(b.safety.torque_limit_Nm)
    assert config.a_hat0 is None  # b has learned nothing
    assert rig.presets.name == "example-patient-b" and rig.presets.saved == b


def test_restart_really_rebuilds_the_session_for_the_other_leg(rig: Rig) -> None:
    rig.swap = True
    old = rig.client
    b = rig.store.load("example-patient-b")
    pause(rig)
    out = rig.presets.load(1, "example-patient-b")
    assert out.ok, out.message
    assert rig.client is not old and not old.loop.running
    st = wait_for(lambda: rig.client.latest() is not None and status(rig), "the rebuilt loop's first tick")
    assert st.paused is True
    assert st.path.l1_m == pytest.approx(b.thigh_length, abs=1e-9)
    assert st.path.l2_m == pytest.approx(b.shank_length, abs=1e-9)
    assert rig.session.status == st
    assert rig.presets.differences() == []
    # Same leg now: gains load without another restart.
    assert rig.session.edit(1, "D_t", 2.0).ok
    assert rig.presets.revert(1).ok
    assert len(rig.restarts) == 1
    assert tunnel(rig) == pytest.approx(b.gains.tunnel_half_width)
    # The saved â of the rebuilt session carries its own leg.
    assert rig.presets.save(1).ok
    saved_b = rig.store.load("example-patient-b")
    assert saved_b.learned.thigh_length == pytest.approx(b.thigh_length)
    assert warm_start(saved_b).problems == ()


def test_restart_applies_the_presets_assistance_level(rig: Rig) -> None:
    rig.swap = True
    a = rig.store.load("example-patient-a")
    assert a.assistance == 0.8
    pause(rig)
    out = rig.presets.load(1, "example-patient-a")
    assert out.ok, out.message
    wait_for(lambda: rig.client.latest() is not None, "the rebuilt loop's first tick")
    rig.session.refresh()
    assert rig.presets.differences() == []
    assert status(rig).assistance == pytest.approx(0.8)


def test_a_failing_restart_is_reported_not_raised(rig: Rig) -> None:
    def failing(config: LoopConfig) -> None:
        rig.restarts.append(config)
        raise ExoffcError("the loop process did not start")

    rig.presets.restart = failing
    pause(rig)
    out = rig.presets.load(1, "example-patient-b")
    assert not out.ok and "did not start" in out.message
    assert len(rig.restarts) == 1
    assert rig.presets.name == "default" and rig.presets.revision == 0
    assert status(rig).paused is True  # the old session is still there


# -- a learned â from another context ------------------------------------------------------------
def _store_with_learned(store: PresetStore, name: str, a_hat: np.ndarray, context_of: str) -> None:
    """A copy of "default" (the session's leg, path and limits) holding an â learned in ``context_of``."""
    base = store.load("default")
    learned = learned_now(a_hat, store.load(context_of), 30.0, 0.004)
    store.save(name, base.model_copy(update={"learned": learned}), who="test", must_exist=False)


def test_a_learned_estimate_from_another_leg_is_offered_not_used_unless_asked(rig: Rig) -> None:
    default = rig.store.load("default")
    foreign = inside_box(default)
    _store_with_learned(rig.store, "default-foreign", foreign, "example-patient-b")
    ws = warm_start(rig.store.load("default-foreign"))
    assert ws.a_hat is None and any("thigh length" in p for p in ws.problems)
    a_frozen = learn_then_freeze(rig)
    # Running: loaded (same leg, path and limits), the estimate is not used.
    out = rig.presets.load(1, "default-foreign")
    assert out.ok, out.message
    assert "learned â not used" in out.message and "thigh length" in out.message
    assert rig.restarts == [] and rig.presets.name == "default-foreign"
    np.testing.assert_array_equal(rig.client.loop.controller.a_hat, a_frozen)
    # Running, asked to use it anyway: it waits for a pause.
    out = rig.presets.load(1, "default-foreign", use_learned_anyway=True)
    assert out.ok, out.message
    assert "used although" in out.message and "load on a pause" in out.message
    np.testing.assert_array_equal(rig.client.loop.controller.a_hat, a_frozen)
    # Paused, not asked: still not used.
    pause(rig)
    out = rig.presets.load(1, "default-foreign")
    assert out.ok and "learned â not used" in out.message, out.message
    np.testing.assert_array_equal(rig.client.loop.controller.a_hat, a_frozen)
    # Paused, asked: â becomes it.
    out = rig.presets.load(1, "default-foreign", use_learned_anyway=True)
    assert out.ok, out.message
    assert "learned â used although" in out.message and "not used" not in out.message
    np.testing.assert_allclose(rig.client.loop.controller.a_hat, foreign, rtol=1e-12, atol=0.0)
    assert rig.restarts == []


def test_a_learned_estimate_outside_the_adaptation_box_is_refused_even_when_asked(rig: Rig) -> None:
    default = rig.store.load("default")
    outside = 2.0 * np.asarray(default.gains.adaptation.upper_bound)
    _store_with_learned(rig.store, "default-outside", outside, "example-patient-b")
    a_frozen = learn_then_freeze(rig)
    set_d_t(rig, 3.0)
    pause(rig)
    rev = rig.presets.revision
    out = rig.presets.load(1, "default-outside", use_learned_anyway=True)
    assert not out.ok
    assert "outside the adaptation box" in out.message and "a1 = " in out.message
    np.testing.assert_array_equal(rig.client.loop.controller.a_hat, a_frozen)
    assert tunnel(rig) == pytest.approx(0.03)  # nothing of the preset was applied
    assert rig.presets.name == "default" and rig.presets.revision == rev
    # Not asked: loaded without it, and the reasons say why.
    out = rig.presets.load(1, "default-outside")
    assert out.ok and "learned â not used" in out.message and "outside" in out.message, out.message
    np.testing.assert_array_equal(rig.client.loop.controller.a_hat, a_frozen)
    assert tunnel(rig) == pytest.approx(0.05)


# -- delete and revert ----------------------------------------------------------------------------
def test_delete_of_the_loaded_preset_is_refused_another_is_deleted(rig: Rig) -> None:
    out = rig.presets.delete(1, "default")
    assert not out.ok and "loaded" in out.message
    assert rig.store.path_of("default").exists()
    out = rig.presets.delete(2, "example-patient-a")
    assert not out.ok and "read-only" in out.message
    assert "example-patient-a" in rig.store.names()
    out = rig.presets.delete(1, "example-patient-a")
    assert out.ok, out.message
    assert "example-patient-a" not in rig.store.names()
    assert rig.presets.revision == 1
    out = rig.presets.load(1, "example-patient-a")
    assert not out.ok and "no preset" in out.message
    out = rig.presets.delete(1, "example-patient-a")
    assert not out.ok and "no preset" in out.message
    assert rig.presets.name == "default"


def test_revert_reloads_the_saved_values(rig: Rig) -> None:
    set_d_t(rig, 3.0)
    assert rig.presets.differences() == [("gains.tunnel_half_width", 0.05, 0.03)]
    out = rig.presets.revert(2)
    assert not out.ok and "read-only" in out.message
    assert tunnel(rig) == pytest.approx(0.03)
    out = rig.presets.revert(1)
    assert out.ok, out.message
    assert tunnel(rig) == pytest.approx(0.05, rel=1e-12)
    assert rig.session.display("D_t") == pytest.approx(5.0)
    assert rig.presets.differences() == []
    wait_for(lambda: abs(rig.client.latest().tunnel_half_width - 0.05) < 1e-12, "D_t to ramp back to 5 cm")
    assert rig.restarts == [] and rig.presets.name == "default"
    assert rig.store.history("default") == []  # revert reads, never writes


def test_revert_resets_the_adaptation_gain_scale_shown(rig: Rig) -> None:
    P0 = np.asarray(rig.presets.saved.gains.adaptation.gain)
    assert rig.session.edit(1, "P_scale", 2.0).ok
    np.testing.assert_allclose(status(rig).gains.adaptation.gain, 2.0 * P0, rtol=1e-12)
    assert rig.presets.revert(1).ok
    np.testing.assert_allclose(status(rig).gains.adaptation.gain, P0, rtol=1e-12)
    assert rig.session.display("P_scale") == 1.0


def test_progression_and_catch_settings_are_saved_with_the_preset_and_loaded_into_the_loop(rig: Rig) -> None:
    """Edited in the session, saved as a new preset, back to the default and loaded again: the loop's settings
    follow the preset each time, and neither schedule is turned on by a load."""
    for key, value in (("progression_rms", 3.0), ("progression_floor", 40.0), ("catch_every", 6),
                       ("catch_level", 50.0)):  # fmt: skip
        out = rig.session.edit(1, key, value)
        assert out.ok, out.message
    assert rig.presets.save(1, "tuned", as_new=True).ok
    saved = rig.store.load("tuned")
    assert (saved.progression.rms_target, saved.progression.floor) == (pytest.approx(0.003), pytest.approx(0.4))
    assert (saved.catch_cycles.every, saved.catch_cycles.level) == (6, pytest.approx(0.5))
    assert rig.presets.differences() == []
    out = rig.presets.load(1, "default")
    assert out.ok, out.message
    st = status(rig)
    assert st.progression_settings == rig.store.load("default").progression and st.catch_settings.every == 10
    assert rig.presets.differences() == []
    out = rig.presets.load(1, "tuned")
    assert out.ok, out.message
    st = status(rig)
    assert st.progression_settings == saved.progression and st.catch_settings == saved.catch_cycles
    assert st.progression is None and st.catch is None, "a load turns neither on"


def test_the_session_goal_is_saved_with_the_preset_and_set_by_a_load(rig: Rig) -> None:
    """Set in the session, it differs from the saved preset until saved; a preset's goal comes back with it."""
    goal = rig.goal
    assert goal is not None and goal.goal.kind == "none"
    assert goal.edit(1, "goal_kind", "steps").ok and goal.edit(1, "goal_steps", 640).ok
    assert [d[0] for d in rig.presets.differences()] == ["session_goal.kind", "session_goal.steps"]
    assert rig.presets.save(1, "with-goal", as_new=True).ok
    assert rig.store.load("with-goal").session_goal == SessionGoal(kind="steps", steps=640)
    assert rig.presets.differences() == []
    assert rig.presets.load(1, "default").ok and goal.goal == SessionGoal()
    assert rig.presets.load(1, "with-goal").ok and goal.goal == SessionGoal(kind="steps", steps=640)


def test_the_leg_side_set_by_the_holder_is_a_difference_until_saved_and_then_in_the_file(rig: Rig) -> None:
    file = rig.store.path_of("default")
    assert rig.presets.leg_side == "right" and rig.store.load("default").leg_side == "right"
    before = file.read_bytes()
    # A viewer cannot change it; a value that is not a side is refused; neither writes nor marks anything.
    out = rig.presets.set_leg_side(2, "left")
    assert not out.ok and "read-only" in out.message
    out = rig.presets.set_leg_side(1, "both")
    assert not out.ok and "right, left" in out.message
    assert rig.presets.leg_side == "right" and rig.presets.differences() == [] and rig.presets.revision == 0
    # The holder's choice is live: shown as differing from the file, which is untouched until saved.
    assert rig.presets.set_leg_side(1, "left").ok
    assert rig.presets.leg_side == "left"
    assert rig.presets.differences() == [("leg_side", "right", "left")]
    assert file.read_bytes() == before
    assert rig.presets.save(1).ok
    assert rig.store.load("default").leg_side == "left" and rig.presets.differences() == []
    # A load brings the saved side back (here the one just saved).
    assert rig.presets.set_leg_side(1, "right").ok
    assert rig.presets.load(1, "default").ok
    assert rig.presets.leg_side == "left"
