"""Natural timing in the control loop (issue 15, formulation §Extension 1): the leg takes the normative share of
stance and the cycle the cadence sets, with less torque and less knee ripple than at constant speed.

Both forms run the same session (``build_loop``: the loop's q̇ estimator, ideal encoders, a passive patient, the
Table 1 leg from (170°, 25°)) for 28 s on a fake clock: the constant-speed default set and the ``natural`` set
(the default gains at 42 steps/min, a 2.857 s cycle, about the constant form's 2.81 s).
"""

from __future__ import annotations

import numpy as np
import pytest

from exoffc_core.control.gains import FieldGains
from exoffc_core.model import gait_data
from exoffc_core.model.gait_data import FOOT_OFF
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.model.path_geometry import foot_curve
from exoffc_core.model.whole_step import WholeStep
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.sim.patient import PatientModel

SECONDS = 28.0


def session(gains: FieldGains, speed_group: str = "Free", reference: str = "rounded"):
    cfg = LoopConfig(gains=gains, patient=PatientModel(effort=0.0), q0=(np.radians(170.0), np.radians(25.0)),
                     history_seconds=SECONDS + 1.0,
                     path=PathChoice(speed_group=speed_group, reference=reference))  # type: ignore[arg-type]  # fmt: skip
    loop = build_loop(cfg, clock=FakeClock())
    loop.run_for(SECONDS)
    loop.step()
    return loop.cycles.completed, loop.history()


@pytest.fixture(scope="module")
def runs():
    return {"constant": session(FieldGains()), "natural": session(FieldGains.natural()),
            "whole_step": session(FieldGains.natural(), reference="whole_step")}  # fmt: skip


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
    q2 = column(history, "q")[_window(history, cycles, 4, 7), 1]
    spectrum = np.abs(np.fft.rfft((q2 - q2.mean()) * np.hanning(len(q2)))) ** 2
    freq = np.fft.rfftfreq(len(q2), 1e-3)
    return float(spectrum[freq > hz].sum()), float(spectrum[freq > hz].sum() / spectrum[1:].sum())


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


def test_less_torque_less_ripple_and_closer_tracking_than_at_constant_speed(runs):
    figures = {}
    for name in ("natural", "constant"):
        cycles, history = runs[name]
        after3 = column(history, "t") >= cycles[3].t_start
        figures[name] = {
            "peak_cmd": float(np.abs(column(history, "tau_cmd")[after3]).max()),
            "ripple": _knee_power_above(history, cycles)[0],
            "rms": [c.rms_abs_d for c in cycles[4:8]],
        }
    natural, constant = figures["natural"], figures["constant"]
    assert natural["peak_cmd"] <= 100.0 and natural["peak_cmd"] < 0.7 * constant["peak_cmd"], figures
    assert natural["ripple"] < 0.5 * constant["ripple"], figures
    assert np.all(np.array(natural["rms"]) < np.array(constant["rms"])), figures


def test_on_the_whole_step_reference_the_foot_reaches_the_normative_heel_strike_and_the_knee_stays_out_of_the_guard(
    runs,
):
    """Issue 15 items 2 and 3 walked: with natural timing on the whole-step reference the tracked foot passes within
    10 mm of the normative heel-strike point (the rounded reference's keeps it ~5 cm away), the knee stays at least
    5° above the 6° where the singularity fade and the knee guard begin, stance keeps its normative share, and the
    torque stays under 100 N·m."""
    angles = gait_data.normative_angles("Free")
    heel_strike = foot_curve(0.494, 0.405, angles.thigh[:1], angles.knee[:1])[0]
    reach = {}
    for name in ("whole_step", "natural"):
        cycles, history = runs[name]
        window = _window(history, cycles, 4, 7)
        reach[name] = float(np.min(np.linalg.norm(column(history, "foot")[window] - heel_strike, axis=1)))
    assert reach["whole_step"] <= 0.010 and reach["natural"] > 0.040, reach
    cycles, history = runs["whole_step"]
    t = column(history, "t")
    steady = t >= cycles[4].t_start
    q2_min = float(np.degrees(column(history, "q")[steady, 1].min()))
    assert q2_min >= 6.0 + 5.0, q2_min
    assert np.degrees(WholeStep().knee_floor) - q2_min < 3.0, q2_min  # it tracks the floor, not far above it
    assert float(np.abs(column(history, "tau_cmd")[t >= cycles[3].t_start]).max()) <= 100.0
    assert abs(_stance_share(history, cycles) - FOOT_OFF["Free"]) <= 0.03
    assert max(c.rms_abs_d for c in cycles[4:9]) <= 0.0025
    durations = np.array([c.duration for c in cycles[2:]])
    assert np.all(np.abs(durations * 42.0 / 120.0 - 1.0) <= 0.03), durations
