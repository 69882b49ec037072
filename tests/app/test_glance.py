"""The session at a glance (``exoffc_app.views.glance``) and the session goal (``presets.session_goal``,
``logic.goal_state``): the figures from synthetic cycles whose values are set here, the verdict's thresholds,
the goal's progress, and the patient's state as JSON."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from pydantic import ValidationError
from stand_ins import fake_status

from exoffc_app.logic.goal_state import GoalState
from exoffc_app.logic.session import Session
from exoffc_app.views.glance import NEAR_FACTOR, VERDICT_COLORS, glance, glance_html, verdict
from exoffc_core.presets.session_goal import SessionGoal
from exoffc_core.runtime.metrics import CycleMetrics
from exoffc_core.runtime.telemetry import (
    FLAG_DISARMED,
    FLAG_FAULT,
    FLAG_PAUSED,
    FLAG_STOP,
    OFFSETS,
    ROW_WIDTH,
    Telemetry,
)


def snapshot(**fields) -> Telemetry:
    row = np.zeros(ROW_WIDTH)
    row[OFFSETS["tunnel_half_width"]] = 0.05
    row[OFFSETS["assistance"]] = 1.0
    row[OFFSETS["compensation"]] = 1.0
    for name, value in fields.items():
        row[OFFSETS[name]] = value
    return Telemetry(row)


def cycle(k: int, duration: float, rms: float) -> CycleMetrics:
    return CycleMetrics(
        cycle=k, t_start=duration * k, duration=duration, samples=int(1000 * duration), rms_abs_d=rms,
        peak_abs_d=2 * rms, fraction_in_tunnel=1.0, robot_positive_work=(1.0, 1.0), patient_positive_work=(1.0, 1.0),
        assistance_ratio=0.5, a_hat_error=0.0, a_hat_error_relative=0.0,
    )  # fmt: skip


def test_steps_are_two_per_cycle_and_the_cadence_is_the_last_cycles() -> None:
    cycles = [cycle(0, 2.0, 0.006), cycle(1, 1.25, 0.003)]
    g = glance(snapshot(tick=61500, t=3.0, d=-0.002, assistance=0.8, compensation=0.6), cycles, 0.004, SessionGoal())
    assert (g.cycles, g.steps) == (2, 4)
    assert g.cadence_steps_per_min == pytest.approx(2 * 60.0 / 1.25)  # 96 steps/min: 2 steps in 1.25 s
    assert g.last_rms_d == 0.003 and g.verdict == "on"
    # The loop's clock (ticks × 1 ms), not the plant's own time, which restarts on Reset pose.
    assert (g.session_time_s, g.field_level, g.compensation_level, g.d) == (61.5, 0.8, 0.6, -0.002)
    assert g.state == "RUNNING" and g.goal_progress is None


def test_before_the_first_cycle_nothing_is_judged() -> None:
    g = glance(snapshot(tick=3000), [], 0.004, SessionGoal())
    assert g.steps == 0 and math.isnan(g.cadence_steps_per_min) and g.verdict == "none"
    text = glance_html(g)
    assert "no cycle yet" in text and "—" in text


@pytest.mark.parametrize(
    ("rms_mm", "expected"),
    [(3.9, "on"), (4.0, "on"), (4.01, "near"), (4.0 * NEAR_FACTOR, "near"), (4.0 * NEAR_FACTOR + 0.01, "off"),
     (math.nan, "none")],
)  # fmt: skip
def test_the_verdict_against_the_target(rms_mm: float, expected: str) -> None:
    assert verdict(rms_mm * 1e-3, 4e-3) == expected


def test_the_rms_tile_changes_colour_when_the_target_is_crossed() -> None:
    """The same last cycle (5 mm) under a target of 6 mm is green, under 4 mm amber, under 3 mm red."""
    cycles = [cycle(0, 1.0, 0.005)]
    colours = {}
    for target in (0.006, 0.004, 0.003):
        text = glance_html(glance(snapshot(tick=10000), cycles, target, SessionGoal()))
        tile = re.search(r"data-glance='rms'.*?color:(#[0-9a-f]{6})'>5\.0", text)
        assert tile, "the RMS tile shows 5.0 mm in a colour"
        colours[target] = tile.group(1)
    assert colours == {0.006: VERDICT_COLORS["on"], 0.004: VERDICT_COLORS["near"], 0.003: VERDICT_COLORS["off"]}


def test_the_panel_shows_every_figure() -> None:
    cycles = [cycle(k, 1.2, 0.002) for k in range(30)]
    g = glance(
        snapshot(tick=125400, t=2.0, assistance=0.65, compensation=0.4),
        cycles,
        0.004,
        SessionGoal(kind="steps", steps=80),
    )
    text = glance_html(g)
    assert ">60<" in text and "(30 cycles)" in text  # steps
    assert ">100<" in text and "steps/min" in text  # 120 / 1.2 s
    assert ">2:05<" in text and "data-seconds='125.4'" in text
    assert ">65<" in text and ">40<" in text  # the levels [%]
    assert "Goal 80 steps" in text and "data-progress='75.0'" in text  # 60 of 80 steps
    assert "target ≤ 4.0 mm" in text


@pytest.mark.parametrize(
    ("flags", "state"),
    [(0, "RUNNING"), (FLAG_PAUSED, "PAUSED"), (FLAG_DISARMED, "DISARMED"), (FLAG_FAULT | FLAG_DISARMED, "FAULT"),
     (FLAG_STOP | FLAG_FAULT | FLAG_DISARMED, "STOPPED (latched)")],
)  # fmt: skip
def test_the_state_and_what_the_patient_reads(flags: int, state: str) -> None:
    g = glance(snapshot(tick=5000, flags=flags, d=np.nan), [cycle(0, 1.0, 0.002)], 0.004, SessionGoal())
    p = g.for_patient()
    assert g.state == state and p["state"] == state and p["running"] == (state == "RUNNING")
    json.dumps(p, allow_nan=False)  # no NaN reaches the page: what is unknown is null
    assert p["d_mm"] is None and p["last_rms_mm"] == 2.0 and p["target_mm"] == 4.0 and p["steps"] == 2
    if state == "RUNNING":
        assert "on target" in p["message"]
    elif state in ("FAULT", "STOPPED (latched)"):
        assert p["message"].startswith("Stopped")


# -- the goal ------------------------------------------------------------------------------------


def test_the_goals_progress_in_steps_and_in_time() -> None:
    assert SessionGoal().progress(500, 600.0) is None
    assert SessionGoal(kind="steps", steps=400).progress(100, 1e6) == 0.25
    assert SessionGoal(kind="steps", steps=400).progress(900, 0.0) == 1.0  # done: full, not past it
    assert SessionGoal(kind="time", time_s=600.0).progress(10**6, 150.0) == 0.25
    assert SessionGoal(kind="time", time_s=900.0).describe() == "15 min"


@pytest.mark.parametrize("bad", [{"kind": "laps"}, {"steps": 0}, {"steps": 10**6}, {"time_s": -1.0},
                                 {"time_s": math.nan}, {"time_s": 1e9}, {"extra": 1}])  # fmt: skip
def test_a_bad_goal_is_refused(bad: dict) -> None:
    with pytest.raises(ValidationError):
        SessionGoal.model_validate(bad)


class _Client:
    def query(self, name, *args, timeout=5.0):
        return fake_status()


def test_only_the_holder_sets_the_goal_and_a_bad_value_changes_nothing() -> None:
    session = Session(_Client())  # type: ignore[arg-type]  # a stand-in answering the status query
    session.connect(1)
    session.connect(2)  # 1 holds control
    goals = GoalState(session)
    assert not goals.edit(2, "goal_kind", "steps").ok and goals.goal.kind == "none"
    assert goals.edit(1, "goal_kind", "time [min]").ok and goals.goal.kind == "time"
    assert goals.edit(1, "goal_minutes", 12.5).ok and goals.goal.time_s == 750.0
    assert goals.display("goal_minutes") == 12.5
    revision = goals.revision
    for key, value in (("goal_steps", 2.5), ("goal_steps", -3), ("goal_minutes", math.inf), ("goal_minutes", "x"),
                       ("goal_kind", "laps"), ("goal_minutes", True), ("nope", 1)):  # fmt: skip
        outcome = goals.edit(1, key, value)
        assert not outcome.ok and outcome.message, (key, value)
    assert goals.revision == revision and goals.goal == SessionGoal(kind="time", time_s=750.0)
    assert goals.edit(1, "goal_steps", 600.0).ok and goals.goal.steps == 600
