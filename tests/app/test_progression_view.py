"""The Progression tab's texts and assistance trajectory, from a real loop's status and cycles (no browser)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoffc_app.views.assistance_plot import CYCLES, assistance_trajectory
from exoffc_app.views.progression_text import catch_markdown, progression_markdown
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.catch_cycles import CatchSettings
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.metrics import CycleMetrics
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.sim.patient import PatientModel


def cycle(k: int, level: float, rms: float, catch: bool = False) -> CycleMetrics:
    return CycleMetrics(k, 2.8 * k, 2.8, 2800, rms, 2 * rms, 1.0, (0.0, 0.0), (0.0, 0.0), math.nan, math.nan,
                        math.nan, field_level=level, catch=catch)  # fmt: skip


def test_the_trajectory_is_on_a_fixed_grid_padded_with_the_first_cycle():
    x, level, rms, catch = assistance_trajectory([])
    assert x.shape == level.shape == (CYCLES,) and x[0] == -(CYCLES - 1) and x[-1] == 0
    assert not level.any() and np.isnan(catch).all()
    cycles = [cycle(0, 1.0, 0.003), cycle(1, 0.95, 0.0031), cycle(2, 0.3, 0.005, catch=True), cycle(3, 0.9, 0.002)]
    x, level, rms, catch = assistance_trajectory(cycles)
    assert level[-4:] == pytest.approx([100.0, 95.0, 30.0, 90.0]) and (level[:-4] == 100.0).all()
    assert rms[-4:] == pytest.approx([3.0, 3.1, 5.0, 2.0]) and (rms[:-4] == 3.0).all()
    assert np.flatnonzero(np.isfinite(catch)).tolist() == [CYCLES - 2] and catch[-2] == pytest.approx(5.0)
    many = [cycle(k, 1.0 - 0.001 * k, 0.003) for k in range(CYCLES + 30)]
    _, level, _, _ = assistance_trajectory(many)
    assert level[0] == pytest.approx(100.0 * (1.0 - 0.001 * 30)), "the last CYCLES cycles"


@pytest.mark.slow
def test_the_texts_say_what_runs_the_level_and_why_it_last_changed():
    loop = build_loop(LoopConfig(patient=PatientModel(effort=0.6), history_seconds=2.0), clock=FakeClock())
    off = loop.status()
    assert "Progressive assistance: off" in progression_markdown(off) and "RMS |d| ≤ 4 mm" in progression_markdown(off)
    assert "Catch cycles: off" in catch_markdown(off, []) and "one cycle in 10 at 30 %" in catch_markdown(off, [])
    loop.run_for(5.0)
    loop.submit(C.StartProgression())
    loop.submit(C.StartCatchCycles(CatchSettings(every=5)))
    loop.run_for(60.0)
    status, cycles = loop.status(), loop.completed_cycles
    text = progression_markdown(status)
    step = status.progression.steps[-1]
    assert "Progressive assistance **on**" in text and f"field level **{100 * status.progression.level:.0f} %**" in text
    assert step["reason"] in text and f"{100 * step['previous']:.0f} → {100 * step['level']:.0f}" in text
    catch = catch_markdown(status, cycles)
    result = status.catch.results[-1]
    assert "Catch cycles **on**" in catch and f"| {result['cycle']} | {1e3 * result['rms_abs_d']:.1f} |" in catch
    assert "median RMS |d|" in catch
    loop.submit(C.PauseProgression(True))
    loop.step()
    assert "Progressive assistance **paused**" in progression_markdown(loop.status())
