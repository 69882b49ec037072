"""A warm start that yields (issue 16, precisions: "a yielding test a strong entrainment cannot fake").

The ``natural`` set on the whole step learns â from a passive patient (0 % effort) for 60 s of a fake clock; then
the same patient walks at 100 % effort for 20 cycles, once entrained at the strongest coupling accepted
(``MAX_ENTRAINMENT``) and once on a free clock (their own cycle, 1/cadence), each with the set's forgetting (Σ:
ρ = 0.1/s on a5–a8) and without it (Σ = 0, switched at the same instant). The figure is the joint torque the model
compensation applies, λ W â (``compensation_torque``), RMS per cycle, against the last passive cycle's.

What it shows: with the default Σ the applied compensation is halved from the fifth cycle on and stays so, whatever
the coupling. Entrained, it is halved without forgetting too: the ``natural`` set's gravity gain (2.5 a_nom²) lets
the gradient itself read the patient's torque as a lighter leg within two cycles (a8 35 → ≈ 3). So it is not the
forgetting that yields here; what the forgetting adds is that the yield holds against a clock that drifts from
the device's: on the free clock, Σ = 0 lets â swing with the beat of the two clocks (up to 0.64 of the passive
compensation), and Σ keeps it at 0.40–0.44. docs/gains.md §Forgetting gives the figures.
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
from exoffc_core.sim.patient import MAX_ENTRAINMENT, PatientModel

L1, L2 = 0.494, 0.405
PASSIVE_S = 60.0
"""[s] of learning at 0 % effort: the natural set's â is steady by then (docs/gains.md)."""
CYCLES = 20
pytestmark = pytest.mark.slow  # four runs of 120 simulated seconds: CI runs them, the fast tier does not


def _without_forgetting(gains: FieldGains) -> FieldGains:
    return gains.model_copy(update={"adaptation": gains.adaptation.model_copy(update={"forgetting_rate": None})})


def _warm_start_then_effort(forgetting: bool, entrainment: float) -> tuple[float, np.ndarray]:
    """The last passive cycle's applied compensation [N·m RMS], and the 20 cycles' after the effort rises."""
    gains = FieldGains.natural()
    config = LoopConfig(gains=gains, path=PathChoice(reference="whole_step"), history_seconds=PASSIVE_S + 70.0)
    loop = build_loop(config, clock=FakeClock())
    loop.run_for(PASSIVE_S)
    assert loop.controller.a_hat[7] > 20.0, "the passive session learned the hip's gravity"
    passive_cycle = loop.completed_cycles[-1]
    switched = len(loop.completed_cycles)  # the cycle in progress is the first with the effort
    commands = [C.SetPatient(PatientModel(effort=1.0, entrainment=entrainment))]
    if not forgetting:
        commands.append(C.SetGains(_without_forgetting(gains)))
    replies = [loop.submit(cmd) for cmd in commands]
    cycle_time = 1.0 / gains.cadence
    loop.run_for((CYCLES + 2) * cycle_time)
    assert all(r.result(0).accepted for r in replies)
    w = telemetry_window(loop.history(), L1, L2)

    def applied(c) -> float:
        rows = (w["t"] >= c.t_start) & (w["t"] < c.t_start + c.duration)
        return rms_torque(w["compensation_torque"][rows])

    after = [c for c in loop.completed_cycles if c.cycle > switched][:CYCLES]
    assert len(after) == CYCLES
    return applied(passive_cycle), np.array([applied(c) for c in after])


RUNS = [(sigma, clock) for sigma in ("default", "zero") for clock in ("entrained", "free")]


@pytest.fixture(scope="module")
def runs():
    coupling = {"entrained": MAX_ENTRAINMENT, "free": 0.0}
    return {(sigma, k): _warm_start_then_effort(sigma == "default", coupling[k]) for sigma, k in RUNS}


@pytest.mark.parametrize("clock", ["entrained", "free"])
def test_with_the_default_forgetting_the_applied_compensation_halves_within_20_cycles(runs, clock, record_property):
    passive, after = runs[("default", clock)]
    ratio = after / passive
    record_property("passive_compensation_Nm", round(passive, 2))
    record_property("ratio_per_cycle", [round(float(r), 3) for r in ratio])
    # 13.7 N·m RMS passive; 0.40–0.44 of it in every cycle from the fifth (measured).
    assert 10.0 < passive < 20.0, passive
    assert np.all(ratio[4:] <= 0.5), ratio
    assert ratio[-1] <= 0.5, ratio


def test_entrained_the_gradient_yields_without_forgetting_too(runs, record_property):
    """The issue's control ("does not with Σ = 0") does not hold for this set: entrained at the strongest coupling,
    Σ = 0 halves the compensation as well, within a few per cent of the default Σ. Pinned, so that a change which
    makes the yield depend on the forgetting (a slower gravity gain) is seen and the documentation follows it."""
    (passive, with_sigma), (_, without) = runs[("default", "entrained")], runs[("zero", "entrained")]
    late = slice(4, None)
    record_property("ratio_cycles_5_20", {"sigma": round(float(np.mean(with_sigma[late]) / passive), 3),
                                          "zero": round(float(np.mean(without[late]) / passive), 3)})  # fmt: skip
    assert np.all(without[late] / passive <= 0.5), without / passive
    assert abs(np.mean(without[late]) - np.mean(with_sigma[late])) <= 0.1 * np.mean(with_sigma[late])


def test_on_a_drifting_clock_forgetting_holds_the_yield_and_without_it_the_estimate_swings(runs, record_property):
    (passive, with_sigma), (_, without) = runs[("default", "free")], runs[("zero", "free")]
    late = slice(4, None)
    spread = {"sigma": float(np.ptp(with_sigma[late]) / passive), "zero": float(np.ptp(without[late]) / passive)}
    record_property("ratio_spread_cycles_5_20", {k: round(v, 3) for k, v in spread.items()})
    record_property("ratio_max_cycles_5_20", {"sigma": round(float(np.max(with_sigma[late]) / passive), 3),
                                              "zero": round(float(np.max(without[late]) / passive), 3)})  # fmt: skip
    # Without Σ the compensation rises back above half of the passive value in some cycle (0.64 measured) and
    # swings over 0.2 of it; with Σ it stays below half, within 0.05 (measured 0.04).
    assert np.max(without[late]) / passive > 0.55, without / passive
    assert spread["zero"] > 3.0 * spread["sigma"], spread
    assert spread["sigma"] < 0.08, spread
