"""The dashboard's timing readout gets its path's figures from the loop it drives: the speed profile's range and the
highest cadence the path was made for (the whole step: 51.3 steps/min for the Table 1 leg; the rounded reference has
no limit of its own), and the readout built from them says that bound."""

from __future__ import annotations

import pytest

from exoffc_app.server import Dashboard
from exoffc_app.views.status_text import timing_text
from exoffc_core.control.gains import FieldGains
from exoffc_core.presets.store import PresetStore
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop


@pytest.mark.parametrize(("preset_name", "highest_steps_per_min"), [("natural", 51.3), ("default", None)])
def test_the_readout_says_the_highest_cadence_of_the_loop_s_path(preset_name, highest_steps_per_min) -> None:
    """The shipped presets: ``natural`` walks the whole step, ``default`` the rounded reference."""
    preset = PresetStore().load(preset_name)
    loop = build_loop(LoopConfig(gains=preset.gains, path=preset.path, history_seconds=2.0), clock=FakeClock())
    client = InThreadClient(loop, start=False)
    dashboard = Dashboard(client, port=0, frame_hz=30.0, preset_name=preset_name, preset=preset)
    dashboard._stop.set()  # its frame thread stopped: nothing is drawn here
    dashboard._thread.join(timeout=5.0)
    try:
        timing = dashboard.path_timing
        lo, hi = timing.shape_range
        assert 0.0 < lo < hi  # g(σ) [m per cycle]: slow at heel strike, fast in swing
        if highest_steps_per_min is None:
            assert timing.highest_cadence is None
        else:
            assert timing.highest_cadence is not None
            assert 120.0 * timing.highest_cadence == pytest.approx(highest_steps_per_min, abs=0.05)
            text = timing_text(FieldGains.natural(), timing)
            assert "this path was made for up to **51.3 steps/min**" in text
        assert dashboard.path_timing is timing  # worked out once per path
    finally:
        dashboard.close()
        client.close()
