"""Assist as needed, measured in the control loop with the simulated patient (fast clock).

The robot's positive work per cycle must fall as the patient's effort rises, and a healthy patient
walks the path by themself when the robot does nothing.
"""

from __future__ import annotations

import numpy as np
import pytest

from exoffc_core.control.gains import FieldGains
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.sim.patient import DEFAULT_ENTRAINMENT, PatientModel

pytestmark = pytest.mark.slow  # closed-loop runs of tens of simulated seconds: CI runs them, the fast tier does not

EFFORTS = (0.0, 0.25, 0.5, 0.75, 1.0)


def steady(mode: str, effort: float, seconds: float = 20.0, gains: FieldGains | None = None, **patient):
    """Natural timing on the whole-step reference (the ``natural`` preset), constant speed on the rounded one."""
    gains = gains or FieldGains()
    path = PathChoice(reference="whole_step" if gains.natural_timing else "rounded")
    config = LoopConfig(gains=gains, patient=PatientModel(effort=effort, **patient), mode=mode, history_seconds=2.0,
                        path=path)  # fmt: skip
    loop = build_loop(config, clock=FakeClock())
    loop.run_for(seconds)
    return loop.completed_cycles[3:]


def _work(runs) -> tuple[list[float], list[float]]:
    robot = [float(np.mean([c.robot_positive_work_total for c in runs[e]])) for e in EFFORTS]
    patient = [float(np.mean([c.patient_positive_work_total for c in runs[e]])) for e in EFFORTS]
    return robot, patient


@pytest.fixture(scope="module", params=[0.0, DEFAULT_ENTRAINMENT], ids=["free clock", "entrained"])
def field_on_runs(request):
    return request.param, {e: steady("field_only", e, entrainment=request.param) for e in EFFORTS}


def test_robot_work_falls_monotonically_with_effort(field_on_runs, record_property):
    entrainment, runs = field_on_runs
    robot, patient = _work(runs)
    record_property("robot_positive_work_J", [round(x, 2) for x in robot])
    record_property("patient_positive_work_J", [round(x, 2) for x in patient])
    assert all(b < a for a, b in zip(robot, robot[1:])), robot
    # At full effort the robot does 22 % of its 0 % work with a free clock, 28 % entrained (the patient's clock
    # is pulled back to the leg, which lags their torque).
    assert robot[-1] <= (0.25 if entrainment == 0.0 else 0.3) * robot[0]
    assert all(b > a for a, b in zip(patient, patient[1:])), patient
    assert patient[0] == pytest.approx(0.0, abs=1e-9), "a patient at 0 % effort is passive: no positive work"
    # The robot's share of the positive work (1 at 0 % effort, by the line above) falls with every step of
    # effort, to under 30 % at full effort.
    ratio = [np.mean([c.assistance_ratio for c in runs[e]]) for e in EFFORTS]
    record_property("assistance_ratio", [round(x, 3) for x in ratio])
    assert all(b < a for a, b in zip(ratio, ratio[1:])) and ratio[-1] < 0.3, ratio


@pytest.mark.parametrize("timing", ["constant", "natural"])
def test_adaptive_mode_with_forgetting_hands_work_back_as_effort_rises(timing, record_property):
    """Issue 16's first acceptance (the default forgetting, the patient entrained, 30 s, cycles 4 on averaged): the
    robot's work falls with every step of effort and the passive leg tracks within 3 mm by cycle 5. The ``natural``
    set on the whole step yields: at full effort the robot does at most 30 % of its 0 % work (24 % measured). The
    constant-speed default does not (69 %): its fast gravity gradient holds a compensation that imposes the device's
    timing on the patient (docs/gains.md §Adaptation that yields). Γ = 0 is reported beside it."""
    gains = FieldGains() if timing == "constant" else FieldGains.natural()
    assert gains.adaptation.forgets
    runs = {e: steady("adaptive", e, seconds=30.0, gains=gains) for e in EFFORTS}
    robot, _ = _work(runs)
    without = gains.replace(adaptation=gains.adaptation.model_copy(update={"forgetting_rate": None}))
    robot_gamma0, _ = _work({e: steady("adaptive", e, seconds=30.0, gains=without) for e in EFFORTS})
    record_property("robot_positive_work_J", [round(x, 2) for x in robot])
    record_property("robot_positive_work_J_gamma0", [round(x, 2) for x in robot_gamma0])
    record_property("robot_work_at_100pct_over_0pct", round(robot[-1] / robot[0], 3))
    record_property("cycle5_rms_mm", round(runs[0.0][2].rms_abs_d * 1e3, 2))
    assert all(b < a for a, b in zip(robot, robot[1:])), robot
    assert runs[0.0][2].cycle == 5 and runs[0.0][2].rms_abs_d <= 0.003, "passive: RMS |d| ≤ 3 mm by cycle 5"
    if timing == "natural":
        assert robot[-1] <= 0.30 * robot[0], robot
    else:
        assert robot[-1] > 0.5 * robot[0], robot  # the default set does not yield: the measure tells the two apart


def test_healthy_patient_walks_the_path_without_the_robot():
    """100 % effort, no assistance at all (mode none): the patient's own gait follows the path."""
    cycles = steady("none", 1.0, seconds=20.0)
    assert all(c.robot_positive_work_total == 0.0 for c in cycles)
    assert cycles[-1].rms_abs_d < 0.005
    assert cycles[-1].fraction_in_tunnel == 1.0


def test_passive_patient_without_the_robot_does_not_walk():
    cycles = steady("none", 0.0, seconds=6.0)
    assert cycles == [], "a passive leg with zero torque never completes a gait cycle"
