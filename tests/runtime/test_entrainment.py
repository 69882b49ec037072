"""A patient who entrains (issue 16, item 3): the simulated patient's gait clock falls into the leg's rhythm.

A patient whose own cycle is 20 % shorter than the device's walks at 100 % effort with the default (adaptive) gains,
on a fake clock. With a free clock (K_e = 0) the robot holds its pace and the two clocks drift apart, whole cycles;
entrained (K_e = 1/s) the patient's clock locks to the leg's phase, and the two stop fighting.
"""

from __future__ import annotations

import numpy as np
import pytest

from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.sim.patient import PatientModel

pytestmark = pytest.mark.slow  # 30 simulated seconds per run: CI runs them, the fast tier does not

PATIENT_CYCLE = 2.38
"""[s]: 20 % shorter than the default set's 2.85 s cycle on the default path."""


def _walk(entrainment: float, seconds: float = 30.0):
    patient = PatientModel(effort=1.0, cycle_time=PATIENT_CYCLE, entrainment=entrainment)
    loop = build_loop(LoopConfig(patient=patient, history_seconds=2.0), clock=FakeClock())
    lag, run, last = [], 0.0, None
    for _ in range(round(seconds / 0.25)):
        loop.run_for(0.25)
        leg_phase = float(column(loop.history(0.01), "gait_phase")[-1])
        diff = (loop.plant.patient.phase(loop.plant.t) - leg_phase) % 1.0
        run += 0.0 if last is None else (diff - last + 0.5) % 1.0 - 0.5  # unwrapped: whole cycles gained count
        last = diff
        lag.append(run)
    return np.array(lag), loop.completed_cycles[3:]


@pytest.fixture(scope="module")
def runs():
    return {k: _walk(k) for k in (0.0, 1.0)}


def test_a_free_clock_drifts_from_the_leg_and_an_entrained_one_locks(runs, record_property):
    (free, free_cycles), (entrained, _) = runs[0.0], runs[1.0]
    late = slice(len(free) // 2, None)  # the last 15 s, sampled every 0.25 s
    t = 0.25 * np.arange(len(free))[late]
    drift = {k: float(np.polyfit(t, lag[late], 1)[0]) for k, lag in (("free", free), ("entrained", entrained))}
    record_property("clock_drift_cycles_per_s", {k: round(v, 4) for k, v in drift.items()})
    # Free: about the patient's cadence less the leg's, 1/2.38 − 1/2.77 ≈ 0.059 cycles/s (a cycle every 17 s; the
    # fit over five cycles of a phase that does not run evenly within the cycle measures 0.049).
    leg_cycle = float(np.mean([c.duration for c in free_cycles]))
    assert 0.7 * (1.0 / PATIENT_CYCLE - 1.0 / leg_cycle) <= drift["free"] <= 1.0 / PATIENT_CYCLE - 1.0 / leg_cycle
    assert abs(drift["entrained"]) < 0.1 * drift["free"], "entrained: the patient keeps step with the leg"
    assert np.ptp(entrained[late]) < 0.2, "and the lag only wobbles within the cycle"


def test_entrainment_brings_the_patient_s_pace_to_the_leg_s_and_the_tracking_closer(runs, record_property):
    (_, free), (_, entrained) = runs[0.0], runs[1.0]
    both = (("free", free), ("entrained", entrained))
    cycle = {k: float(np.mean([c.duration for c in cycles])) for k, cycles in both}
    rms = {k: float(np.mean([c.rms_abs_d for c in cycles])) for k, cycles in both}
    record_property("cycle_s", {k: round(v, 3) for k, v in cycle.items()})
    record_property("rms_abs_d_mm", {k: round(1e3 * v, 2) for k, v in rms.items()})
    assert rms["entrained"] < 0.8 * rms["free"]
    # The robot keeps near its own cycle either way (adaptive mode holds the pace); entrained, the patient no longer
    # pulls against it, so the leg's cycle is the device's within 10 %.
    assert abs(cycle["entrained"] - 2.85) < 0.1 * 2.85
