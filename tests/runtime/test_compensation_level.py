"""The compensation level holds in the loop (formulation §Extension 2; issue 16, item 1).

With F = λ Y â + F_total, adapting while λ < 1 drives λ â → a: â grows to a/λ and undoes the level, and restoring
λ = 1 then applies 1/λ times the compensation. The law adapts only at λ = 1, so the level scales what is applied
and never what is learned. The simulated Table 1 leg, a passive patient, a fake clock: at 100 % to the steady state
(20 s for the default set on the rounded reference; 60 s for the ``natural`` set on the whole step, whose slower
gravity estimate takes longer), 30 s at 50 %, then back to 100 % for 5 s.
"""

from __future__ import annotations

import numpy as np
import pytest
from compensation_torque import rms_torque, telemetry_window

from exoffc_core.control.gains import FieldGains
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop

L1, L2 = 0.494, 0.405
pytestmark = pytest.mark.slow  # 55 simulated seconds of the loop: CI runs it, the fast tier does not


def _window(loop, seconds: float) -> dict[str, np.ndarray]:
    return telemetry_window(loop.history(seconds), L1, L2)


def _applied(w: dict[str, np.ndarray]) -> float:
    """RMS |λ W â| [N·m] over the window: the joint torque the compensation applies."""
    return rms_torque(w["compensation_torque"])


SETS = {
    "default": (FieldGains(), PathChoice(reference="rounded"), 20.0),
    "natural": (FieldGains.natural(), PathChoice(reference="whole_step"), 60.0),
}


@pytest.fixture(scope="module", params=list(SETS))
def level_run(request):
    gains, path, warm_up = SETS[request.param]
    loop = build_loop(LoopConfig(gains=gains, path=path, history_seconds=40.0), clock=FakeClock())
    loop.run_for(warm_up)
    steady = _window(loop, 5.0)
    down = loop.submit(C.SetCompensation(0.5))
    loop.run_for(30.0)
    assert down.result(0).accepted
    half = _window(loop, 25.0)  # after the 1 s ramp
    a_half = loop.controller.a_hat
    up = loop.submit(C.SetCompensation(1.0))
    loop.run_for(5.0)
    assert up.result(0).accepted
    restored = _window(loop, 5.0)
    return request.param, (steady, half, a_half, restored)


def _after_the_ramp(w: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The second after the 1 s ramp back to 100 % (the window's samples 1000–2000 at 1 kHz)."""
    return {name: v[1000:2000] for name, v in w.items()}


def test_the_level_halves_the_applied_compensation_and_the_estimate_holds(level_run, record_property):
    name, (steady, half, a_half, _) = level_run
    assert np.all(half["compensation"] == 0.5)
    ratio = _applied(half) / _applied(steady)
    record_property("applied_compensation_ratio_at_50pct", round(ratio, 3))
    # Not undone: on the code that adapted at λ < 1 this was 0.95 (â had grown toward a/λ). It is not 0.5 exactly
    # because W(q, q̇) itself changes: under half the compensation the leg walks otherwise (0.42 here, with â the
    # same to the bit, below). The natural set's stiffer pull holds the leg nearer its path: half, ±10 % (0.46).
    assert (0.45 <= ratio <= 0.55) if name == "natural" else (0.35 <= ratio <= 0.6), ratio
    # Nothing was learned at 50 %: â is where the ramp down left it, every sample of the phase.
    np.testing.assert_array_equal(half["a_hat"], np.tile(a_half, (len(half["a_hat"]), 1)))


def test_restoring_the_level_does_not_over_compensate(level_run, record_property):
    name, (steady, half, _, restored) = level_run
    max_steady, max_half = float(np.max(np.abs(steady["d"]))), float(np.max(np.abs(half["d"])))
    max_ramp, max_after = float(np.max(np.abs(restored["d"][:1000]))), float(np.max(np.abs(restored["d"][1000:])))
    figures = {"steady": max_steady, "at_50pct": max_half, "restore_ramp": max_ramp, "after": max_after}
    record_property("max_abs_d_mm", {k: round(1e3 * v, 2) for k, v in figures.items()})
    # The four seconds after the 1 s ramp back to 100 %: within 1.5 × the steady deviation.
    assert max_after <= 1.5 * max_steady, (max_steady, max_after)
    if name == "default":
        assert max_ramp <= 1.5 * max_steady, (max_steady, max_ramp)  # and the ramp itself too
    else:
        # At 50 % the natural set's leg on the whole step runs up to ~12 mm off to the end of the phase (the default's
        # only in its first seconds), so the ramp back starts there; it adds no excursion of its own (11.76 against
        # 11.74 mm: its first ticks continue the last cycle's).
        assert max_ramp <= 1.1 * max_half, (max_half, max_ramp)
    # The compensation back at 100 % is the steady one, not 1/λ of it (Eq. 33 while λ < 1 would have grown â).
    ratio = _applied(_after_the_ramp(restored)) / _applied(steady)
    record_property("applied_compensation_ratio_after_restore", round(ratio, 3))
    assert ratio == pytest.approx(1.0, abs=0.15), ratio
