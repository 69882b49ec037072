"""The whole-step reference is made for natural timing up to a highest cadence (docs/path.md): every place the law is
set up refuses a constant speed on it, and a cadence above that highest, with the reason, and leaves what ran before
unchanged."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from exoffc_core.batch.loop import LegBatch
from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import FieldGains, check_timing
from exoffc_core.errors import GainSetNotAllowed
from exoffc_core.model.gait_path import WHOLE_STEP, GaitPath
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.sim.patient import PatientModel

WHOLE = PathChoice(reference="whole_step")


@pytest.fixture(scope="module")
def whole_step() -> GaitPath:
    return GaitPath.normative(regularization=WHOLE_STEP)


def test_the_rule(whole_step):
    rounded = GaitPath.normative()
    check_timing(FieldGains(), rounded)
    check_timing(FieldGains.natural(), whole_step)
    with pytest.raises(GainSetNotAllowed, match="made for natural timing"):
        check_timing(FieldGains(), whole_step)
    assert rounded.natural_timing_only is False and rounded.highest_cadence is None
    check_timing(FieldGains.natural(180.0), rounded)  # the rounded reference has no cadence limit of its own
    highest = 120.0 * whole_step.highest_cadence
    check_timing(FieldGains.natural(math.floor(highest * 10) / 10), whole_step)
    with pytest.raises(GainSetNotAllowed, match=rf"cadence 52.0 steps/min is above the {highest:.1f} steps/min"):
        check_timing(FieldGains.natural(52.0), whole_step)


def test_the_highest_cadence_is_where_the_foot_s_normal_acceleration_reaches_its_bound(whole_step):
    """At the highest cadence f, f² |κ| (g |C'|)² reaches ``normal_acceleration`` (12.5 m/s²) once round the loop, in
    late swing as the foot comes down (gait phase 0.95, κ about 118 1/m: the data's own curve, not the heel-strike
    turn): 51.3 steps/min on the Table 1 leg's Free whole step. c² κ itself is checked against the foot walked in time
    in tests/model/test_reference_demand.py."""
    f = whole_step.highest_cadence
    s = np.linspace(0.0, whole_step.length, 8192, endpoint=False)
    accel = f**2 * np.array([whole_step.centripetal(si) for si in s])
    i = int(np.argmax(accel))
    assert accel[i] == pytest.approx(WHOLE_STEP.normal_acceleration, rel=2e-3)
    assert 51.0 < 120.0 * f < 51.6
    assert 0.93 < whole_step.gait_phase(s[i]) < 0.97 and 100.0 < abs(whole_step.curvature(s[i])) < 130.0
    # The bound sets the cadence: twice the acceleration, √2 times the cadence, on the same path.
    doubled = dataclasses.replace(WHOLE_STEP, normal_acceleration=2.0 * WHOLE_STEP.normal_acceleration)
    assert GaitPath.normative(regularization=doubled).highest_cadence == pytest.approx(math.sqrt(2.0) * f, rel=1e-9)


def test_a_wider_heel_strike_turn_does_not_buy_a_higher_cadence():
    """Why the shape is left as the data has it (``model.whole_step``): bounding the turn's |κ| lower makes the foot
    faster through late swing, and c² κ there rises: the highest cadence falls (51.3 → 48.7 steps/min at 120 1/m)."""
    wider = GaitPath.normative(regularization=dataclasses.replace(WHOLE_STEP, tip_curvature=120.0))
    assert wider.highest_cadence is not None
    assert 120.0 * wider.highest_cadence < 49.5


def test_the_controller_refuses_a_constant_speed_on_the_whole_step_and_keeps_its_gains(whole_step):
    with pytest.raises(GainSetNotAllowed):
        AdaptiveFFC(whole_step, gains=FieldGains())
    ctrl = AdaptiveFFC(whole_step, gains=FieldGains.natural())
    with pytest.raises(GainSetNotAllowed):
        ctrl.ramp_gains(FieldGains(), 1.0)
    assert ctrl.gains == FieldGains.natural()
    ctrl.ramp_gains(FieldGains.natural(50.0), 1.0)  # another cadence is fine
    with pytest.raises(GainSetNotAllowed, match="above the"):
        ctrl.ramp_gains(FieldGains.natural(60.0), 1.0)
    assert ctrl.gains == FieldGains.natural(50.0)
    with pytest.raises(GainSetNotAllowed, match="above the"):
        AdaptiveFFC(whole_step, gains=FieldGains.natural(60.0))
    AdaptiveFFC(GaitPath.normative(), gains=FieldGains())  # the rounded reference takes both


def test_the_loop_refuses_the_command_and_walks_on_with_natural_timing():
    with pytest.raises(GainSetNotAllowed):
        build_loop(LoopConfig(gains=FieldGains(), path=WHOLE), clock=FakeClock())
    loop = build_loop(LoopConfig(gains=FieldGains.natural(), path=WHOLE, patient=PatientModel()), clock=FakeClock())
    loop.run_for(0.2)
    pending = loop.submit(C.SetGains(FieldGains()))
    loop.run_for(0.1)
    result = pending.result(timeout=5.0)
    assert not result.accepted and "made for natural timing" in result.reason
    assert loop.controller.gains == FieldGains.natural()
    t = loop.latest().t
    loop.run_for(0.1)
    assert loop.latest().t > t
    faster = loop.submit(C.SetGains(FieldGains.natural(60.0)))
    loop.run_for(0.1)
    result = faster.result(timeout=5.0)
    assert not result.accepted and "above the 51.3 steps/min this reference was made for" in result.reason
    assert loop.controller.gains == FieldGains.natural()


def test_the_batch_refuses_it():
    with pytest.raises(GainSetNotAllowed):
        LegBatch((PatientModel(),), gains=FieldGains(), path=WHOLE, q0=np.radians([[170.0, 25.0]]))
    LegBatch((PatientModel(),), gains=FieldGains.natural(), path=WHOLE, q0=np.radians([[170.0, 25.0]]))
    with pytest.raises(GainSetNotAllowed, match="above the"):
        LegBatch((PatientModel(),), gains=FieldGains.natural(60.0), path=WHOLE, q0=np.radians([[170.0, 25.0]]))
