"""Catch cycles (issue 16, item 5): the schedule by itself, then in the loop with the simulated patient.

The loop runs adaptive mode with the default set on a fake clock (the patient entrained), catch cycles every K = 5
cycles at the default level (30 %) and abort bound (15 mm) unless a test says otherwise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from finished_recording import stop_and_load
from pydantic import ValidationError
from stand_ins import HardwareStandIn

from exoffc_core import GaitPath
from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.progression import ProgressionSettings
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.catch_cycles import ABORT_RAMP_S, CatchCycles, CatchSettings
from exoffc_core.runtime.loop import ControlLoop, FakeClock
from exoffc_core.runtime.metrics import CycleMetrics, cycles_from_history
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import FLAG_CATCH, column
from exoffc_core.sim.patient import PatientModel

EVERY5 = CatchSettings(every=5)


def cycle(k: int, duration: float = 2.8) -> CycleMetrics:
    return CycleMetrics(k, 0.0, duration, 2800, 0.002, 0.005, 1.0, (0.0, 0.0), (0.0, 0.0), math.nan, math.nan,
                        math.nan, field_level=0.3)  # fmt: skip


# ---------------------------------------------------------------------------------------------- the schedule


def test_one_cycle_in_k_is_caught_after_a_ramp_down_over_the_cycle_before_it():
    c = CatchCycles(EVERY5, base_level=0.8)
    phases, changes, scored = [], [], []
    for k in range(10):
        scored.append(c.scores())
        change, catching = c.after_cycle(cycle(k), 0.8)
        phases.append(c.phase)
        changes.append(change)
        assert catching == (c.phase == "catch")
    assert phases == ["ordinary", "ramping_down", "catch", "restoring", "ordinary"] * 2
    down, up = changes[1], changes[3]
    assert (down.level, up.level) == (0.3, 0.8)
    assert down.seconds == pytest.approx(0.9 * 2.8) and up.seconds == EVERY5.min_ramp_seconds
    # On a short cycle the ramp down still takes at least min_ramp_seconds (1 s).
    short = CatchCycles(CatchSettings(every=4))
    assert short.after_cycle(cycle(0, 0.6), 1.0)[0].seconds == 1.0
    # The progression judges the ordinary cycles only: not the ramp-down, the catch or the restoring cycle.
    assert scored == [True, True, False, False, False] * 2
    assert [r["cycle"] for r in c.results] == [3, 8] and not any(r["aborted"] for r in c.results)


def test_no_catch_while_the_level_in_force_is_already_at_or_below_the_catch_level():
    c = CatchCycles(EVERY5, base_level=0.2)  # e.g. progressive assistance at its 20 % floor; the catch at 30 %
    for k in range(12):
        change, catching = c.after_cycle(cycle(k), 0.2)
        assert change is None and not catching and c.phase == "ordinary" and c.scores()
    assert not c.results
    change, _ = c.after_cycle(cycle(12), 0.8)  # the level back above it: the next period catches again
    assert change is None and c.after_cycle(cycle(13), 0.8)[0].level == 0.3


def test_past_the_bound_a_catch_is_aborted_and_the_level_goes_back_fast():
    c = CatchCycles(EVERY5, base_level=0.9)
    for k in range(3):
        c.after_cycle(cycle(k), 0.9)
    assert c.phase == "catch" and c.watching
    assert c.during_tick(0.014) is None
    back = c.during_tick(-0.016)
    assert back is not None and back.level == 0.9 and back.seconds == ABORT_RAMP_S and "aborted" in back.reason
    assert c.phase == "restoring" and not c.watching and c.during_tick(0.05) is None
    c.after_cycle(cycle(3), 0.9)  # the aborted catch cycle ends: its figures kept, marked aborted
    assert c.phase == "ordinary" and c.results[-1]["cycle"] == 3 and c.results[-1]["aborted"]
    # A non-finite d aborts too, also during the ramp-down; end() gives the level to go back to.
    d = CatchCycles(EVERY5, base_level=0.7)
    d.after_cycle(cycle(0), 0.7)
    d.after_cycle(cycle(1), 0.7)
    assert d.phase == "ramping_down" and d.during_tick(math.nan).level == 0.7 and d.results[-1]["aborted"]
    e = CatchCycles(EVERY5, base_level=0.6)
    assert e.end() is None
    for k in range(3):
        e.after_cycle(cycle(k), 0.6)
    assert e.end() == 0.6 and e.phase == "ordinary" and e.ordinary == 0


def test_settings_are_checked():
    with pytest.raises(ValidationError):
        CatchSettings(every=3)  # no room for the ramp, the catch and the restore
    with pytest.raises(ValidationError):
        CatchSettings(level=1.2)
    with pytest.raises(ValidationError):
        CatchSettings(min_ramp_seconds=0.1)
    assert CatchSettings().on_hardware is False


# ---------------------------------------------------------------------------------------------- in the loop


def catching(effort: float, seconds: float, settings: CatchSettings = EVERY5, tmp_path=None, **config):
    loop = build_loop(LoopConfig(patient=PatientModel(effort=effort), history_seconds=seconds + 10.0, **config),
                      clock=FakeClock())  # fmt: skip
    if tmp_path is not None:
        loop.submit(C.StartRecording(str(tmp_path), "session"))
    loop.run_for(10.0)
    started = loop.submit(C.StartCatchCycles(settings))
    loop.run_for(max(seconds, 0.01))
    assert started.result(0).accepted
    return loop


@pytest.mark.slow
def test_catch_cycles_run_at_the_reduced_level_marked_in_the_metrics_and_the_recording(tmp_path, record_property):
    """Every 5th cycle at 30 %, the one before it ramping down, the one after back up: marked in the cycle metrics
    and the telemetry flag, each ramp in the event log; the session's level (status) stays the clinician's."""
    loop = catching(0.5, 0.01, tmp_path=tmp_path)
    during = []
    for _ in range(300):  # 30 s: catch cycles 6 and 11 and the ordinary ones around them; the status says 100 %
        loop.run_for(0.1)
        if loop.catch.phase == "catch":
            during.append(loop.status().assistance)
    cycles = loop.completed_cycles
    caught = [c for c in cycles if c.catch]
    record_property("catch_cycles", [(c.cycle, round(c.rms_abs_d * 1e3, 2), round(c.peak_abs_d * 1e3, 2))
                                     for c in caught])  # fmt: skip
    assert [c.cycle for c in caught] == [6, 11]
    assert all(c.field_level == pytest.approx(0.3, abs=0.01) for c in caught)
    ordinary = [c for c in cycles if c.cycle >= 4 and (c.cycle - 1) % 5 not in (0, 4, 1)]
    assert ordinary and all(c.field_level == pytest.approx(1.0) for c in ordinary)
    assert during and all(level == 1.0 for level in during)
    assert loop.fault is None and not any(r["aborted"] for r in loop.status().catch.results)
    rec = stop_and_load(loop, tmp_path)
    flagged = (column(rec.rows, "flags").astype(np.int64) & FLAG_CATCH) != 0
    t = column(rec.rows, "t")
    first = caught[0]
    inside = (t > first.t_start + 0.01) & (t < first.t_start + first.duration - 0.01)
    assert flagged[inside].all() and not flagged[t < first.t_start - 0.01].any()
    # Recomputed from the recording, the same cycles are catch cycles (the flag in their rows).
    offline = cycles_from_history(rec.rows, loop.controller.path.length, loop.period)
    assert [c.cycle for c in offline if c.catch] == [c.cycle for c in cycles if c.catch]
    events = [e["detail"] for e in rec.events if e["kind"] == "catch"]
    assert any("ramp down" in e["reason"] for e in events) and any("catch cycle begins" in e["reason"] for e in events)
    assert any("back to the level in force" in e["reason"] for e in events)


@pytest.mark.slow
def test_a_catch_at_zero_is_aborted_by_the_bound_without_a_fault():
    """At 0 % the leg leaves the path at the heel-strike cusp late in the ramp-down: the 15 mm bound aborts the
    catch, the level is back within the abort ramp, no safety fault latches (with a 30 mm bound the knee's velocity
    limit latched one: see catch_cycles)."""
    loop = catching(0.5, 30.0, CatchSettings(every=5, level=0.0))
    results = loop.status().catch.results
    assert loop.fault is None
    assert results and all(r["aborted"] for r in results)
    assert loop.status().assistance == 1.0
    # After each abort the level is back at 100 % within the abort ramp (and a tick).
    h = loop.history()
    level, d = column(h, "assistance"), np.abs(column(h, "d"))
    t = column(h, "t")
    past = np.flatnonzero(np.diff((d > 0.015).astype(int)) == 1) + 1
    assert len(past)
    for i in past:
        later = (t >= t[i] + ABORT_RAMP_S + 0.002) & (t <= t[i] + ABORT_RAMP_S + 0.1)
        assert np.all(level[later] == 1.0), t[i]


@pytest.mark.slow
def test_the_progression_does_not_score_catch_cycles_and_a_level_by_hand_ends_a_catch():
    loop = build_loop(LoopConfig(patient=PatientModel(effort=0.6), history_seconds=2.0), clock=FakeClock())
    loop.run_for(5.0)
    loop.submit(C.StartProgression(ProgressionSettings()))
    loop.submit(C.StartCatchCycles(EVERY5))
    loop.run_for(120.0)
    steps = loop.status().progression.steps
    assert steps, "an active patient on target: the progression stepped down"
    # A step comes after an ordinary cycle: the ramp-down (cycle before a catch), the catch and the restoring cycle
    # are not judged.
    by_index = {c.cycle: c for c in loop.completed_cycles}
    catch_cycles = {c.cycle for c in by_index.values() if c.catch}
    assert catch_cycles
    skipped = {k + dk for k in catch_cycles for dk in (-1, 0, 1)}
    assert not {s["cycle"] for s in steps} & skipped, (steps, sorted(catch_cycles))
    # A catch ramps down from the progression's level and returns to it.
    caught = [c for c in loop.completed_cycles if c.catch]
    assert all(c.field_level == pytest.approx(0.3, abs=0.01) for c in caught)
    while loop.catch.phase != "catch":
        loop.run_for(0.1)
    loop.submit(C.SetAssistance(0.7))
    loop.run_for(1.5)
    assert loop.catch.phase == "ordinary" and loop.controller.assistance == pytest.approx(0.7)
    assert loop.status().progression.level == pytest.approx(0.7)


@pytest.mark.slow
def test_a_fault_during_a_catch_returns_the_session_level():
    loop = catching(0.5, 0.0)
    while loop.catch.phase != "catch":
        loop.run_for(0.1)
    assert loop.controller.assistance == pytest.approx(0.3)
    loop.submit(C.Stop())
    loop.run_for(0.1)
    assert loop.fault is not None and loop.catch.phase == "ordinary"
    assert loop.controller.assistance == 1.0 and loop.status().assistance == 1.0


def test_stop_ends_a_catch_and_hardware_needs_its_settings_to_allow_it():
    plant = HardwareStandIn()
    loop = ControlLoop(plant, AdaptiveFFC(GaitPath.normative()), clock=plant.clock)
    refused = loop.submit(C.StartCatchCycles(EVERY5))
    loop.step()
    assert not refused.result(0).accepted and "on_hardware" in refused.result(0).reason and loop.catch is None
    allowed = loop.submit(C.StartCatchCycles(EVERY5.model_copy(update={"on_hardware": True})))
    loop.step()
    assert allowed.result(0).accepted and loop.status().catch is not None
    narrowed = loop.submit(C.SetCatchSettings(EVERY5))  # running on hardware: the new settings must keep it allowed
    loop.step()
    assert not narrowed.result(0).accepted and loop.catch.settings.on_hardware
    stopped = loop.submit(C.StopCatchCycles())
    loop.step()
    assert stopped.result(0).accepted and loop.status().catch is None


def test_the_loop_starts_with_the_configured_settings_and_start_uses_them():
    settings = CatchSettings(every=7, level=0.4)
    progression = ProgressionSettings(rms_target=0.003)
    loop = build_loop(LoopConfig(catch_cycles=settings, progression=progression), clock=FakeClock())
    status = loop.status()
    assert status.catch_settings == settings and status.progression_settings == progression
    assert status.catch is None and status.progression is None
    loop.submit(C.StartCatchCycles())
    loop.submit(C.StartProgression())
    loop.step()
    assert loop.catch.settings == settings and loop.progression.settings == progression
    changed = ProgressionSettings(rms_target=0.005, floor=0.5)
    loop.submit(C.SetAssistance(0.3))
    loop.submit(C.SetProgressionSettings(changed))
    loop.step()
    assert loop.progression.settings == changed and loop.progression.level == 0.5, "brought up to the new floor"
    assert loop.controller.assistance_target == 0.5
    # A study's replay: progressive assistance on from the first tick, as the batched loop ran it.
    replay = build_loop(LoopConfig(progression=progression, start_progression=True), clock=FakeClock())
    assert replay.status().progression is not None and replay.progression.settings == progression


@pytest.mark.slow
def test_progressive_assistance_turned_on_during_a_catch_starts_from_the_session_level():
    """Turned on while a catch cycle runs at 30 %, progressive assistance starts from the level the catch returns to
    (100 %), not the catch's, and the catch ends back at it."""
    loop = catching(0.5, 0.01)
    while loop.catch.phase != "catch":
        loop.run_for(0.1)
    assert loop.controller.assistance == pytest.approx(0.3)
    loop.submit(C.StartProgression())
    loop.run_for(0.5)
    assert loop.progression.level == 1.0 and loop.catch.phase == "ordinary"
    assert loop.controller.assistance == 1.0


@pytest.mark.slow
def test_catch_cycles_started_again_during_a_catch_return_to_the_session_level_first():
    loop = catching(0.5, 0.01)
    while loop.catch.phase != "catch":
        loop.run_for(0.1)
    loop.submit(C.StartCatchCycles(CatchSettings(every=6)))
    loop.run_for(0.5)
    assert loop.catch.settings.every == 6 and loop.catch.phase == "ordinary" and loop.catch.base_level == 1.0
    assert loop.controller.assistance == 1.0 and loop.status().assistance == 1.0
