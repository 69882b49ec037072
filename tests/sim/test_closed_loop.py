"""Closed-loop acceptance: the paper's reproduction (continuous) and the practical 1 kHz loop (sampled).

Figures are computed from real simulations of the Table 1 leg on the regularized reference path,
â(0) = 0; the thresholds are the issue's, so that a clamp or a loose threshold cannot pass them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoffc_core import FieldGains, simulate_continuous, simulate_sampled

pytestmark = pytest.mark.slow  # closed-loop runs of tens of simulated seconds: CI runs them, the fast tier does not

START_POSES_DEG = [(170.0, 25.0), (180.0, 25.0), (180.0, 35.0)]
PAPER_D0_M = {(170.0, 25.0): 0.0189, (180.0, 25.0): 0.0177, (180.0, 35.0): 0.03}


def window_max_abs(t: np.ndarray, x: np.ndarray, t0: float, t1: float) -> float:
    m = (t >= t0) & (t <= t1)
    return float(np.max(np.abs(x[m])))


@pytest.fixture(scope="module")
def paper_runs(leg, path):
    return {
        pose: simulate_continuous(
            leg, path, FieldGains.paper(), np.radians(pose), 40.0, method="BDF", output_rate_hz=200
        )
        for pose in START_POSES_DEG
    }


@pytest.mark.parametrize("pose", START_POSES_DEG)
def test_paper_reproduction_continuous(paper_runs, pose, record_property):
    """Paper gains, â(0) = 0: |d| ≤ 2 mm over 10–40 s, ≤ 0.5 mm over 30–40 s, v_t → c within 2 %."""
    r = paper_runs[pose]
    c = FieldGains.paper().free_speed
    d0 = float(r.d[0])
    # The start distance is reported beside the paper's (its data is Bovi's adults, ours Schwartz's children).
    record_property("d0_mm", round(d0 * 1000, 2))
    record_property("paper_d0_mm", PAPER_D0_M[pose] * 1000)
    assert 0.010 < d0 < 0.045, "the start poses lie 1–4 cm inside the loop"
    assert window_max_abs(r.t, r.d, 10.0, 40.0) <= 0.002
    assert window_max_abs(r.t, r.d, 30.0, 40.0) <= 0.0005
    last = r.t >= 30.0
    assert abs(np.mean(r.v_t[last]) - c) <= 0.02 * c
    assert np.all(np.isfinite(r.a_hat))


def test_paper_gains_without_the_error_gate_meet_the_papers_own_claim(leg, path, record_property):
    """The plain Eq. 33 law (no gate): |d| of the order of 1 mm after the transient, as the paper reports.

    The tighter ≤ 0.5 mm over 30–40 s of the acceptance needs the gate (docs/gains.md).
    """
    ungated = FieldGains.paper().adaptation.model_copy(update={"error_gate": None})
    gains = FieldGains.paper().replace(adaptation=ungated.model_dump())
    r = simulate_continuous(leg, path, gains, np.radians(START_POSES_DEG[0]), 40.0, method="BDF", output_rate_hz=200)
    late = window_max_abs(r.t, r.d, 30.0, 40.0)
    record_property("ungated_max_abs_d_30_40_mm", round(late * 1000, 3))
    assert window_max_abs(r.t, r.d, 10.0, 40.0) <= 0.002
    assert 0.0005 < late <= 0.002


def steady_rms(result, first: int, last: int) -> float:
    cycles = result.cycles()
    return float(np.mean([c["rms_d_m"] for c in cycles[first : last + 1]]))


@pytest.fixture(scope="module")
def sampled_runs(leg, path):
    gains = FieldGains()
    runs = {}
    for pose in START_POSES_DEG:
        q0 = np.radians(pose)
        runs[pose] = {
            "adaptive": simulate_sampled(leg, path, gains, q0, 27.0),
            "field_only": simulate_sampled(leg, path, gains, q0, 15.0, mode="field_only"),
            "known_omega0": simulate_sampled(leg, path, gains, q0, 15.0, mode="known", exact_frame=False),
        }
    return runs


@pytest.mark.parametrize("pose", START_POSES_DEG)
def test_sampled_default_gains_converge(sampled_runs, pose, record_property):
    """1 kHz, default gains, â(0) = 0: RMS |d| ≤ 3 mm by cycle 5, not rising over 5–8; τ_cmd ≤ 100 N·m after cycle 3."""
    r = sampled_runs[pose]["adaptive"]
    cycles = r.cycles()
    assert len(cycles) >= 9, "the foot keeps walking: at least 9 cycles in 27 s"
    rms = [c["rms_d_m"] for c in cycles]
    record_property("rms_d_mm_per_cycle", [round(x * 1000, 2) for x in rms])
    record_property("limited_ms_per_cycle", [round(c["limited_s"] * 1000, 1) for c in cycles])
    assert rms[5] <= 0.003
    assert all(x <= 0.003 for x in rms[5:9])
    # "Not rising": no cycle of 6–8 above cycle 5 by more than 10 %, and the trend over 5–8 not upward.
    assert max(rms[6:9]) <= 1.1 * rms[5]
    assert np.polyfit(np.arange(5, 9), rms[5:9], 1)[0] <= 1e-5
    for c in cycles[3:]:
        assert c["peak_tau1_cmd_Nm"] <= 100.0 and c["peak_tau2_cmd_Nm"] <= 100.0
        assert c["limited_s"] == 0.0
    durations = [c["duration_s"] for c in cycles if math.isfinite(c["duration_s"])]
    assert all(2.0 <= x <= 4.0 for x in durations[1:]), durations
    inside = r.t > r.t[-1] - 10.0
    assert np.all(np.abs(r.d[inside]) < FieldGains().tunnel_half_width)


@pytest.mark.parametrize("pose", START_POSES_DEG)
def test_what_each_part_buys(sampled_runs, pose, record_property):
    """Field only is ≥ 3× worse, known parameters with the paper's Ω = 0 form ≥ 1.5× worse than adaptive."""
    runs = sampled_runs[pose]
    adaptive = steady_rms(runs["adaptive"], 5, 8)
    field_only = steady_rms(runs["field_only"], 2, 3)
    known_omega0 = steady_rms(runs["known_omega0"], 2, 3)
    record_property(
        "rms_mm", {"adaptive": adaptive * 1e3, "field_only": field_only * 1e3, "known_omega0": known_omega0 * 1e3}
    )
    assert field_only >= 3.0 * adaptive
    assert known_omega0 >= 1.5 * adaptive


def test_known_model_exact_frame_tracks_closely(leg, path):
    """With the true parameters and the exact rotating frame, the 1 kHz field tracks to well under a millimetre."""
    r = simulate_sampled(leg, path, FieldGains(), np.radians(START_POSES_DEG[0]), 12.0, mode="known")
    assert steady_rms(r, 2, 2) < 0.0005


def test_no_assistance_falls_away(leg, path):
    """Mode 'none' commands zero torque: the unassisted leg swings down under gravity, its knee straightens
    into hyperextension (the passive leg has no end stop) and the supervisor latches ROM_PAST there."""
    r = simulate_sampled(leg, path, FieldGains(), np.radians(START_POSES_DEG[0]), 3.0, mode="none")
    assert np.all(r.tau == 0.0)
    assert r.fault is not None and "knee ROM_PAST" in r.fault, r.fault
    assert np.min(r.q[:, 1]) < -math.radians(5.0)
    assert np.max(np.abs(r.q[-1] - r.q[0])) > math.radians(20.0)
    assert np.all(np.isnan(r.d[r.t > 0.2]))  # no law ran after the fault
