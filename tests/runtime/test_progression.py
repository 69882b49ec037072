"""Progressive assistance (issue 16, item 4): the state machine by itself, then in the loop with the simulated patient.

The loop runs adaptive mode on a fake clock, the patient entrained, the default targets (per-cycle RMS |d| ≤ 4 mm,
peak ≤ 10 mm; N = 5, M = 2, 5-point steps, floor 20 %), with the default set on its rounded reference and, where
said, the ``natural`` set on the whole step (the shipped ``natural`` preset), whose compensation yields.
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
from exoffc_core.control.gains import FieldGains
from exoffc_core.control.progression import Progression, ProgressionSettings
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop import ControlLoop, FakeClock
from exoffc_core.runtime.metrics import CycleMetrics
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.sim.patient import PatientModel

DEFAULT = ProgressionSettings()
SETS = {"default": FieldGains(), "natural": FieldGains.natural()}


def config(effort: float, gains_name: str = "default") -> LoopConfig:
    gains = SETS[gains_name]
    path = PathChoice(reference="whole_step" if gains.natural_timing else "rounded")
    return LoopConfig(gains=gains, path=path, patient=PatientModel(effort=effort), history_seconds=2.0)


def cycle(k: int, rms: float, peak: float | None = None) -> CycleMetrics:
    """A completed cycle with these figures (the rest are not read)."""
    peak = 2.5 * rms if peak is None else peak
    return CycleMetrics(k, 0.0, 2.8, 2800, rms, peak, 1.0, (0.0, 0.0), (0.0, 0.0), math.nan, math.nan, math.nan)


# ---------------------------------------------------------------------------------------------- the rule


def test_n_cycles_on_target_step_down_and_never_below_the_floor():
    p = Progression(DEFAULT, 0.4)
    levels = []
    for k in range(40):
        p.after_cycle(cycle(k, 0.001))
        levels.append(p.level)
    # One step per N = 5 judged cycles, with the 2 cycles after each step not judged: 0.40 → 0.20, then the floor.
    assert levels[:20] == [0.4] * 4 + [0.35] * 7 + [0.3] * 7 + [0.25] * 2
    assert min(levels) == DEFAULT.floor and levels[-1] == DEFAULT.floor
    assert [s.level for s in p.steps] == [0.35, 0.3, 0.25, 0.2]
    assert all("5 cycles on target" in s.reason for s in p.steps)


def test_m_cycles_off_target_step_up_and_never_above_the_ceiling():
    p = Progression(DEFAULT, 0.9)
    p.after_cycle(cycle(0, 0.005))
    assert p.level == 0.9, "one cycle off target is not enough"
    step = p.after_cycle(cycle(1, 0.005))
    assert step is not None and step.level == pytest.approx(0.95) and "2 cycles off target" in step.reason
    for k in range(2, 2 + DEFAULT.settle_after_up):  # the leg's time to come back: not judged
        assert p.after_cycle(cycle(k, 0.005)) is None
    for k in range(12, 40):
        p.after_cycle(cycle(k, 0.005))
    assert p.level == DEFAULT.ceiling
    # An on-target cycle between off-target ones restarts the count.
    q = Progression(DEFAULT, 0.5)
    for k, rms in enumerate((0.005, 0.001, 0.005, 0.001)):
        assert q.after_cycle(cycle(k, rms)) is None


def test_a_peak_past_the_safety_bound_or_a_lost_cycle_steps_up_at_once():
    p = Progression(DEFAULT, 0.5)
    for k in range(4):
        p.after_cycle(cycle(k, 0.001))
    step = p.after_cycle(cycle(4, 0.001, peak=0.031))  # would have been the fifth on target but for the peak
    assert step is not None and step.level == pytest.approx(0.55) and "safety bound" in step.reason
    assert p.on_count == 0
    # While settling after it, the safety bound still acts at once; NaN (the path was lost) is past it.
    assert p.after_cycle(cycle(5, math.nan, math.nan)).level == pytest.approx(0.6)


def test_a_level_that_failed_is_not_stepped_down_to_until_the_patient_has_held_above_it():
    s = DEFAULT
    p = Progression(s, 0.4)
    p.after_cycle(cycle(0, 0.005))
    assert p.after_cycle(cycle(1, 0.005)).level == pytest.approx(0.45) and p.failed == 0.4
    k = 2
    for _ in range(s.settle_after_up):
        p.after_cycle(cycle(k, 0.001))
        k += 1
    held = []
    for _ in range(s.retry_after * s.cycles_on_target - 1):  # on target just above the failed level
        held.append(p.after_cycle(cycle(k, 0.001)))
        k += 1
    assert all(h is None for h in held) and p.level == pytest.approx(0.45), "0.40 failed: not again yet"
    for _ in range(s.cycles_on_target):
        p.after_cycle(cycle(k, 0.001))
        k += 1
    assert p.level == pytest.approx(0.4) and p.failed is None, "held long enough above it: tried once more"


def test_paused_holds_and_an_override_restarts_from_the_holder_s_level():
    p = Progression(DEFAULT, 0.5)
    p.paused = True
    assert all(p.after_cycle(cycle(k, 0.001)) is None for k in range(12)) and p.level == 0.5
    p.paused = False
    for k in range(3):
        p.after_cycle(cycle(k, 0.001))
    p.override(0.7)
    assert (p.level, p.on_count, p.failed) == (0.7, 0, None)
    for k in range(4):
        assert p.after_cycle(cycle(k, 0.001)) is None  # the count started again at the override
    assert p.after_cycle(cycle(4, 0.001)).level == pytest.approx(0.65)


def test_settings_are_checked():
    with pytest.raises(ValidationError, match="floor"):
        ProgressionSettings(floor=0.8, ceiling=0.6)
    with pytest.raises(ValidationError, match="safety_peak"):
        ProgressionSettings(peak_target=0.03, safety_peak=0.02)
    with pytest.raises(ValidationError):
        ProgressionSettings(step=0.0)
    assert Progression(DEFAULT, 0.05).level == DEFAULT.floor  # a start below the floor is brought up to it


# ---------------------------------------------------------------------------------------------- in the loop


def progressing(effort: float, seconds: float, settings: ProgressionSettings = DEFAULT, tmp_path=None,
                gains_name: str = "default"):  # fmt: skip
    loop = build_loop(config(effort, gains_name), clock=FakeClock())
    if tmp_path is not None:
        loop.submit(C.StartRecording(str(tmp_path), "session"))
    loop.run_for(5.0)
    started = loop.submit(C.StartProgression(settings))
    loop.run_for(seconds)
    assert started.result(0).accepted
    return loop


def _levels(loop: ControlLoop) -> list[tuple[int, float]]:
    status = loop.status().progression
    assert status is not None
    return [(s["cycle"], s["level"]) for s in status.steps]


@pytest.mark.slow
def test_a_passive_patient_the_level_comes_down_while_on_target_and_never_below_the_floor(record_property):
    """The default set, a passive patient: the level comes down from 100 % while the leg tracks on target, never
    below the floor; where it fails, it goes back up. It does not settle within one step: the leg drifts off target
    slowly at low levels (over tens of cycles) and takes as long to come back, so the level wanders over about four
    steps (recorded here; docs/loop.md). The natural set settles (below)."""
    loop = progressing(0.0, 800.0)
    steps = _levels(loop)
    levels = [level for _, level in steps]
    record_property("steps", steps)
    last = loop.completed_cycles[-1].cycle
    late = [level for k, level in steps if k > last - 100] + [loop.status().progression.level]
    record_property("band_last_100_cycles", [min(late), max(late)])
    assert levels[:8] == pytest.approx([0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6]), "down while on target"
    assert min(levels) >= DEFAULT.floor
    assert any(b > a for a, b in zip(levels, levels[1:])), "where it fails, it steps back up"


@pytest.mark.slow
@pytest.mark.parametrize("effort", [0.0, 0.5])
def test_with_the_natural_set_a_patient_of_constant_effort_settles(effort, record_property):
    """Issue 16's control: a patient of constant effort settles, no oscillation wider than one step. With the natural
    set the learned compensation carries the leg on target at every level, so the level comes down one step per
    N + settle cycles to the floor and stays there for the rest of the 800 s (about 280 cycles)."""
    loop = progressing(effort, 800.0, gains_name="natural")
    steps = _levels(loop)
    record_property("steps", steps)
    levels = [level for _, level in steps] + [loop.status().progression.level]
    last = loop.completed_cycles[-1].cycle
    late = [level for k, level in steps if k > last - 100] + [loop.status().progression.level]
    assert max(late) - min(late) <= DEFAULT.step + 1e-9, late
    assert all(b <= a for a, b in zip(levels, levels[1:])), levels
    assert levels[-1] == pytest.approx(DEFAULT.floor) and last >= 250, (levels[-1], last)


@pytest.mark.slow
def test_a_patient_whose_effort_falls_gets_the_level_back_within_m_cycles(record_property):
    """An active patient brings the level down; then they stop (0 %): the first step up comes within M cycles of
    the first cycle off target once the 2 cycles after the last step down have passed."""
    loop = progressing(0.6, 250.0)
    low = loop.status().progression.level
    assert low <= 0.5, "an active patient on target: the level came well down"
    first = loop.completed_cycles[-1].cycle + 1
    loop.submit(C.SetPatient(PatientModel(effort=0.0)))
    loop.run_for(90.0)
    settled = max([k for k, _ in _levels(loop) if k < first], default=0) + DEFAULT.settle_cycles
    cycles = [c for c in loop.completed_cycles if c.cycle >= max(first, settled + 1)]
    off = [c.cycle for c in cycles if not Progression.on_target(c, DEFAULT)]
    ups = [k for k, level in _levels(loop) if k >= first]
    record_property("first_off_and_first_up", [off[:1], ups[:1]])
    assert off, "the passive leg at this level goes off target"
    assert ups and ups[0] <= off[0] + DEFAULT.cycles_off_target - 1, (off[:5], ups[:5])


@pytest.mark.slow
@pytest.mark.parametrize("gains_name", list(SETS))
def test_effort_rising_over_ten_minutes_hands_the_field_back(gains_name, tmp_path, record_property):
    """Effort from 20 % to 80 % over 10 minutes of loop time (a step of 5 points every 50 s): the field's level
    falls as effort rises, the level never below the floor, and every change is in the recording's event log with
    its reason. With the natural set the robot's work falls too (it hands work back) and the leg is off its RMS
    target no more than M cycles in a row; with the default set both are recorded, not met (docs/loop.md): its
    compensation takes over what the field hands back."""
    loop = build_loop(config(0.2, gains_name), clock=FakeClock())
    loop.submit(C.StartRecording(str(tmp_path), "session"))
    loop.run_for(5.0)
    loop.submit(C.StartProgression(DEFAULT))
    levels = []
    for k, effort in enumerate(np.linspace(0.2, 0.8, 13)):
        if k:
            loop.submit(C.SetPatient(PatientModel(effort=float(effort))))
        loop.run_for(50.0)
        levels.append(loop.status().progression.level)
    record_property("field_level_every_50s", [round(x, 2) for x in levels])
    steps = loop.status().progression.steps
    assert levels[-1] < levels[0] and levels[-1] <= 0.5, levels
    assert min(s["level"] for s in steps) >= DEFAULT.floor
    off = [c.rms_abs_d > DEFAULT.rms_target for c in loop.completed_cycles[3:]]
    run = longest = 0
    for o in off:
        run = run + 1 if o else 0
        longest = max(longest, run)
    work = [c.robot_positive_work_total for c in loop.completed_cycles]
    first, last = float(np.mean(work[3:23])), float(np.mean(work[-20:]))
    record_property("longest_run_off_rms_target", longest)
    record_property("robot_work_J_first_and_last_20_cycles", [round(first, 2), round(last, 2)])
    if gains_name == "natural":
        assert longest <= DEFAULT.cycles_off_target, longest
        assert last < 0.5 * first, (first, last)
    logged = [e for e in stop_and_load(loop, tmp_path).events if e["kind"] == "progression"]
    assert [e["detail"]["level"] for e in logged] == [s["level"] for s in steps]
    assert all(e["detail"]["reason"] for e in logged)


@pytest.mark.slow
def test_after_a_fault_the_level_returns_to_the_clinician_s_and_the_progression_holds():
    loop = progressing(0.5, 80.0)
    assert loop.status().progression.level < 1.0
    loop.submit(C.Stop())
    loop.run_for(0.1)
    status = loop.status()
    assert status.fault is not None and status.progression.paused
    assert status.assistance == 1.0, "re-armed, the session starts at the clinician's level"
    assert status.progression.level == 1.0


def test_on_hardware_only_when_its_settings_allow_it():
    plant = HardwareStandIn()
    loop = ControlLoop(plant, AdaptiveFFC(GaitPath.normative()), clock=plant.clock)
    refused = loop.submit(C.StartProgression(DEFAULT))
    loop.step()
    result = refused.result(0)
    assert not result.accepted and "on_hardware" in result.reason and loop.status().progression is None
    allowed = loop.submit(C.StartProgression(DEFAULT.model_copy(update={"on_hardware": True})))
    loop.step()
    assert allowed.result(0).accepted and loop.status().progression is not None
