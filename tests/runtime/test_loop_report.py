"""What the loop reports of itself (``runtime.loop_report``): the status and a recording's settings."""

from __future__ import annotations

import json

from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.status import LoopStatus
from exoffc_core.sim.patient import PatientModel


def test_the_status_follows_the_loop_one_field_per_fact():
    loop = build_loop(LoopConfig(history_seconds=2.0, ramp_seconds=0.0), clock=FakeClock())
    loop.run_for(0.05)
    st = loop.status()
    assert isinstance(st, LoopStatus)
    assert (st.source, st.armed, st.paused, st.fault, st.mode) == ("simulated", True, False, None, "adaptive")
    assert st.path.length_m == loop.controller.path.length and st.path.l1_m == loop.controller.path.l1
    loop.submit(C.Pause())
    loop.submit(C.SetTunnelWidth(0.05))
    loop.run_for(0.01)
    st = loop.status()
    assert st.paused and st.gains.tunnel_half_width == 0.05


def test_the_settings_a_recording_keeps_are_json_and_name_the_session():
    patient = PatientModel(effort=0.4, seed=3)
    loop = build_loop(LoopConfig(history_seconds=2.0, patient=patient), clock=FakeClock())
    settings = json.loads(json.dumps(loop.settings()))
    assert settings["rate_hz"] == 1000.0 and settings["plant"] == "simulated"
    assert settings["gains"]["tunnel_half_width"] == loop.controller.gains.tunnel_half_width
    assert settings["path"]["l1_m"] == loop.controller.path.l1
    assert settings["velocity_cutoff_hz"] == loop.velocity.cutoff_hz
    assert settings["patient"]["effort"] == 0.4
