"""The whole-step reference is made for natural timing (docs/path.md): every place the law is set up refuses a
constant speed on it, with the reason, and leaves what ran before unchanged."""

from __future__ import annotations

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


def test_the_rule():
    check_timing(FieldGains(), False)
    check_timing(FieldGains.natural(), True)
    with pytest.raises(GainSetNotAllowed, match="made for natural timing"):
        check_timing(FieldGains(), True)
    assert GaitPath.normative().natural_timing_only is False


def test_the_controller_refuses_a_constant_speed_on_the_whole_step_and_keeps_its_gains(whole_step):
    with pytest.raises(GainSetNotAllowed):
        AdaptiveFFC(whole_step, gains=FieldGains())
    ctrl = AdaptiveFFC(whole_step, gains=FieldGains.natural())
    with pytest.raises(GainSetNotAllowed):
        ctrl.ramp_gains(FieldGains(), 1.0)
    assert ctrl.gains == FieldGains.natural()
    ctrl.ramp_gains(FieldGains.natural(50.0), 1.0)  # another cadence is fine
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


def test_the_batch_refuses_it():
    with pytest.raises(GainSetNotAllowed):
        LegBatch((PatientModel(),), gains=FieldGains(), path=WHOLE, q0=np.radians([[170.0, 25.0]]))
    LegBatch((PatientModel(),), gains=FieldGains.natural(), path=WHOLE, q0=np.radians([[170.0, 25.0]]))
