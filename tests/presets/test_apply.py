"""From a session to a preset and back: the learned â is stored with its context and restores only where it applies."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from exoffc_core.model.path_choice import PathChoice
from exoffc_core.presets.apply import learned_now, loop_config, warm_start
from exoffc_core.presets.schema import (
    PresetError,
)
from exoffc_core.presets.store import PresetStore
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import build_loop

SHIPPED = Path(__file__).resolve().parents[2] / "presets"


@pytest.fixture()
def store(tmp_path: Path) -> PresetStore:
    for f in SHIPPED.glob("*.json"):
        shutil.copy(f, tmp_path / f.name)
    return PresetStore(tmp_path)


@pytest.mark.slow
def test_tune_save_close_start_again_and_the_learned_model_is_restored(store: PresetStore) -> None:
    """A session learns for 12 s; its â is saved in the preset; a new session from that preset starts from it."""
    preset = store.load("example-patient-a")
    config, ws = loop_config(preset)
    assert ws.a_hat is None and config.a_hat0 is None, "nothing learned yet: â(0) = 0"
    loop = build_loop(config, clock=FakeClock())
    loop.run_for(12.0)
    a_hat = loop.controller.a_hat
    assert np.any(a_hat != 0.0)
    rms = loop.completed_cycles[-1].rms_abs_d
    learned = learned_now(a_hat, preset, learning_time=12.0, final_rms_d=rms)
    store.save("example-patient-a", preset.model_copy(update={"learned": learned}), who="test")
    loop.close()
    # "Next week": everything closed, the preset opened again.
    again = PresetStore(store.directory).load("example-patient-a")
    assert again.learned is not None and again.learned.final_rms_d_m == pytest.approx(rms)
    config2, ws2 = loop_config(again)
    assert ws2.problems == () and config2.a_hat0 == tuple(a_hat)
    loop2 = build_loop(config2, clock=FakeClock())
    np.testing.assert_array_equal(loop2.controller.a_hat, a_hat)
    loop2.close()


def test_a_learned_estimate_from_another_leg_or_path_is_offered_with_reasons_not_used(store: PresetStore) -> None:
    a = store.load("example-patient-a")
    learned = learned_now(np.full(8, 0.1), a, 5.0, 0.002)
    b = store.load("example-patient-b").model_copy(update={"learned": learned})
    ws = warm_start(b)
    assert ws.a_hat is None
    assert any("thigh length" in p for p in ws.problems) and any("shank length" in p for p in ws.problems)
    other_path = a.model_copy(update={"learned": learned, "path": PathChoice(speed_group="Fast")})
    assert any("path" in p for p in warm_start(other_path).problems)
    config, _ = loop_config(b)
    assert config.a_hat0 is None


def test_a_learned_estimate_outside_the_adaptation_box_is_not_used(store: PresetStore) -> None:
    a = store.load("example-patient-a")
    upper = np.asarray(a.gains.adaptation.upper_bound)
    learned = learned_now(2.0 * upper, a, 5.0, 0.002)
    ws = warm_start(a.model_copy(update={"learned": learned}))
    assert ws.a_hat is None and len(ws.problems) == 8 and "outside" in ws.problems[0]


def test_the_preset_limits_and_patient_reach_the_loop(store: PresetStore) -> None:
    b = store.load("example-patient-b")
    config, _ = loop_config(b, start_paused=True)
    assert config.torque_limit == min(b.safety.torque_limit_Nm)
    assert config.patient == b.simulated_patient
    loop = build_loop(config, clock=FakeClock())
    assert loop.paused and loop.controller.gains == b.gains
    limits = loop.supervisor.limits  # the supervisor enforces the preset's own limits, per joint
    assert limits.torque_limit == b.safety.torque_limit_Nm
    np.testing.assert_allclose(np.degrees(limits.q_min), [b.safety.q1_range_deg[0], b.safety.q2_range_deg[0]])
    np.testing.assert_allclose(np.degrees(limits.q_max), [b.safety.q1_range_deg[1], b.safety.q2_range_deg[1]])
    assert loop.controller.path.l1 == pytest.approx(b.thigh_length)
    loop.close()


def test_a_preset_whose_lengths_no_simulated_leg_has_is_refused_for_simulation(store: PresetStore) -> None:
    p = store.load("default").model_copy(update={"thigh_length": 0.45})
    with pytest.raises(PresetError, match="simulated_patient"):
        loop_config(p)
