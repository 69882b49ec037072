"""Natural gait in the control loop (issue 15, formulation §Extension 1): with the ``natural`` set on the whole-step
reference (the shipped ``natural`` preset) the leg takes the normative share of stance and the cycle the cadence sets,
reaches the normative heel strike, tracks within 1.5 mm from its fifth cycle and keeps the knee out of the guard band,
with less torque and less knee ripple than the constant-speed default on its rounded reference.

Every session goes through ``build_loop`` (the loop's q̇ estimator, ideal encoders, a passive patient, the Table 1
leg, â(0) = 0) on a fake clock: 28 s from (170°, 25°) unless said otherwise. Natural timing runs on the whole-step
reference and constant speed on the rounded one (constant speed on the whole step is refused: control.gains).
"""

from __future__ import annotations

import numpy as np
import pytest

from exoffc_core.control.gains import FieldGains
from exoffc_core.control.law_kernel import SINGULAR_FULL
from exoffc_core.model import gait_data
from exoffc_core.model.gait_data import FOOT_OFF
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.model.path_geometry import foot_curve
from exoffc_core.model.whole_step import WholeStep
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.sim.patient import PatientModel
from exoffc_core.spectrum import power_above

SECONDS = 28.0
START_POSES_DEG = ((170.0, 25.0), (180.0, 25.0), (180.0, 35.0))
"""The paper's three start poses (q1, q2) [°]."""
GUARD_DEG = np.degrees(SINGULAR_FULL)
"""Below this knee angle the singularity fade and the knee guard act (6°)."""


def session(gains: FieldGains, speed_group: str = "Free", pose_deg=START_POSES_DEG[0], seconds: float = SECONDS):
    reference = "whole_step" if gains.natural_timing else "rounded"
    cfg = LoopConfig(gains=gains, patient=PatientModel(effort=0.0), q0=tuple(np.radians(pose_deg)),  # type: ignore[arg-type]
                     history_seconds=seconds + 1.0,
                     path=PathChoice(speed_group=speed_group, reference=reference))  # type: ignore[arg-type]  # fmt: skip
    loop = build_loop(cfg, clock=FakeClock())
    loop.run_for(seconds)
    loop.step()
    return loop.cycles.completed, loop.history()


@pytest.fixture(scope="module")
def runs():
    return {"constant": session(FieldGains()), "natural": session(FieldGains.natural())}


def _window(history, cycles, first: int, last: int) -> np.ndarray:
    # Rows of cycles first … last (0-based indices of the completed cycles).
    t = column(history, "t")
    return (t >= cycles[first].t_start) & (t < cycles[last].t_start + cycles[last].duration)


def _stance_share(history, cycles, speed_group: str = "Free") -> float:
    # The foot's events on the path: stance while the gait phase of P_d is before foot off, over cycles 4–8.
    phase = column(history, "gait_phase")[_window(history, cycles, 3, 7)]
    return float(np.mean(phase < FOOT_OFF[speed_group]))


def _knee_power_above(history, cycles, hz: float = 4.0) -> tuple[float, float]:
    # The knee angle's power above ``hz`` over cycles 5–8 (Hann window), and its share of the power above DC.
    return power_above(column(history, "q")[_window(history, cycles, 4, 7), 1], 1e-3, hz)


def test_the_cycle_takes_what_the_cadence_sets(runs):
    cycles, _ = runs["natural"]
    target = FieldGains.natural().cycle_time(1.0)
    assert target == pytest.approx(60.0 / 42.0 * 2.0)
    durations = np.array([c.duration for c in cycles[3:]])
    assert len(durations) >= 5
    assert np.all(np.abs(durations / target - 1.0) <= 0.03), durations


def test_stance_takes_the_normative_share_of_the_cycle(runs):
    """Within 3 points of the normative 59 % (Free); at constant speed stance gets what its length gives (51 %)."""
    natural = _stance_share(runs["natural"][1], runs["natural"][0])
    constant = _stance_share(runs["constant"][1], runs["constant"][0])
    assert abs(natural - FOOT_OFF["Free"]) <= 0.03, natural
    assert abs(constant - FOOT_OFF["Free"]) > 0.05, constant  # the measure tells the two apart


@pytest.mark.slow
@pytest.mark.parametrize("group", ["Very Slow", "Slow", "Fast", "Very Fast"])
def test_stance_takes_each_speed_group_s_normative_share(group, record_property):
    """On each group's own path and timing, within 3 points of its foot off (0.68 Very Slow … 0.56 Very Fast); at
    constant speed stance gets about 51 % whatever the group, farther off."""
    natural = _stance_share(*reversed(session(FieldGains.natural(), group)), group)
    constant = _stance_share(*reversed(session(FieldGains(), group)), group)
    record_property("stance_share", {"natural": round(natural, 3), "constant": round(constant, 3),
                                     "normative": FOOT_OFF[group]})  # fmt: skip
    assert abs(natural - FOOT_OFF[group]) <= 0.03, natural
    assert abs(constant - FOOT_OFF[group]) > abs(natural - FOOT_OFF[group]) + 0.02, constant


def test_less_torque_less_ripple_and_closer_tracking_than_at_constant_speed(runs, record_property):
    """Against the constant-speed default on its rounded reference (the paper's form, and the product before natural
    gait), over cycles 5–8: the knee's power above 4 Hz is lower, though not the tenth issue 15 asks: the whole step's
    reference alone, walked exactly, holds more than that tenth (its regularization at heel strike, near full
    extension: tests/model/test_reference_ripple.py), and the slow gravity estimate still learns."""
    figures = {}
    for name in ("natural", "constant"):
        cycles, history = runs[name]
        after3 = column(history, "t") >= cycles[3].t_start
        figures[name] = {
            "peak_cmd": float(np.abs(column(history, "tau_cmd")[after3]).max()),
            "ripple": _knee_power_above(history, cycles)[0],
            "rms": [c.rms_abs_d for c in cycles[4:8]],
        }
    record_property("figures", figures)
    natural, constant = figures["natural"], figures["constant"]
    assert natural["peak_cmd"] <= 100.0 and natural["peak_cmd"] < 0.7 * constant["peak_cmd"], figures
    assert natural["ripple"] < 0.9 * constant["ripple"], figures
    assert np.all(np.array(natural["rms"]) < 0.5 * np.array(constant["rms"])), figures


def test_on_the_whole_step_reference_the_foot_reaches_the_normative_heel_strike_and_the_knee_stays_out_of_the_guard(
    runs,
):
    """Issue 15 items 2 and 3 walked: the tracked foot passes within 10 mm of the normative heel-strike point (the
    rounded reference keeps it ~5 cm away), and from the fifth cycle the knee stays at least 3.5° above the 6° where
    the singularity fade and the knee guard begin (while the gravity estimate learns; in steady state 6°, below)."""
    angles = gait_data.normative_angles("Free")
    heel_strike = foot_curve(0.494, 0.405, angles.thigh[:1], angles.knee[:1])[0]
    reach = {}
    for name in ("natural", "constant"):
        cycles, history = runs[name]
        window = _window(history, cycles, 4, 7)
        reach[name] = float(np.min(np.linalg.norm(column(history, "foot")[window] - heel_strike, axis=1)))
    assert reach["natural"] <= 0.010 and reach["constant"] > 0.040, reach
    cycles, history = runs["natural"]
    t = column(history, "t")
    q2_min = float(np.degrees(column(history, "q")[t >= cycles[4].t_start, 1].min()))
    assert q2_min >= GUARD_DEG + 3.5, q2_min


@pytest.mark.slow
@pytest.mark.parametrize("pose_deg", START_POSES_DEG, ids=lambda p: f"{p[0]:.0f},{p[1]:.0f}")
def test_the_passive_leg_walks_the_whole_step_within_1_5_mm_from_its_fifth_cycle(pose_deg, record_property):
    """Issue 15's acceptance, from each of the paper's start poses, â(0) = 0: per-cycle RMS |d| ≤ 1.5 mm from cycle 5
    on, commanded torque ≤ 100 N·m after cycle 3, every cycle from the third within 3 % of 1 / cadence, and stance
    within 3 points of the normative 59 %."""
    cycles, history = session(FieldGains.natural(), pose_deg=pose_deg)
    t = column(history, "t")
    rms = [c.rms_abs_d for c in cycles[4:]]
    peak = float(np.abs(column(history, "tau_cmd")[t >= cycles[3].t_start]).max())
    durations = np.array([c.duration for c in cycles[2:]])
    stance = _stance_share(history, cycles)
    record_property("figures", {"rms_mm": [round(x * 1e3, 2) for x in rms], "peak_Nm": round(peak, 1),
                                "cycle_s": durations.round(3).tolist(), "stance": round(stance, 3)})  # fmt: skip
    assert len(rms) >= 5 and max(rms) <= 0.0015, rms
    assert peak <= 100.0, peak
    assert np.all(np.abs(durations * FieldGains.natural().cadence - 1.0) <= 0.03), durations
    assert abs(stance - FOOT_OFF["Free"]) <= 0.03, stance


@pytest.mark.slow
def test_in_steady_state_the_knee_tracks_the_whole_step_s_floor_far_from_the_guard(record_property):
    """A 60 s session: over the last four cycles the knee comes no lower than 2° under the reference's 13° floor, 4.5°
    clear of the guard band, and the tracking is under 1 mm."""
    cycles, history = session(FieldGains.natural(), seconds=60.0)
    t = column(history, "t")
    last = t >= cycles[-4].t_start
    q2_min = float(np.degrees(column(history, "q")[last, 1].min()))
    record_property("knee_min_deg", round(q2_min, 2))
    assert q2_min >= np.degrees(WholeStep().knee_floor) - 2.0 and q2_min >= GUARD_DEG + 4.5, q2_min
    assert max(c.rms_abs_d for c in cycles[-4:]) <= 0.001
