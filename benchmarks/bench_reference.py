"""The two references side by side (docs/path.md): the normative knots each keeps, its turn and gap, its knee
against the normative mean ± 1 SD and its knee's power above 4 Hz walked exactly, what walking
it asks of the actuators at a cadence (``model.reference_demand``, and how long the dashboard takes to work it out),
and the leg walking it with natural timing (the loop's q̇ estimator, ideal encoders, a passive patient, 28 s on a
fake clock; with --loop, also the whole step at three cadences up to the highest it was made for).

    .venv/bin/python benchmarks/bench_reference.py [--loop]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from exoffc_core.control.gains import FieldGains
from exoffc_core.model import gait_data, reference_walk
from exoffc_core.model.gait_data import FOOT_OFF, SPEED_GROUPS
from exoffc_core.model.kinematics import inverse_kinematics
from exoffc_core.model.leg_model import LegParams, parameter_vector
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.model.path_geometry import distance_to_polyline, foot_curve
from exoffc_core.model.reference_demand import reference_torques
from exoffc_core.model.reference_knee import knee_against_normative
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.sim.patient import PatientModel
from exoffc_core.spectrum import power_above

L1, L2 = 0.494, 0.405


def geometry(reference: str, group: str) -> str:
    path = build_path(PathChoice(speed_group=group, reference=reference), L1, L2)  # type: ignore[arg-type]
    angles = gait_data.normative_angles(group)
    dist = distance_to_polyline(foot_curve(L1, L2, angles.thigh, angles.knee), path.sample(4096)) * 1e3
    stance = angles.phase < FOOT_OFF[group]
    kappa = max(abs(path.curvature(s)) for s in np.linspace(0.0, path.length, 2048, endpoint=False))
    rep = path.report
    assert rep is not None
    return (f"| {reference} | {group} | {dist[0]:.1f} | {dist[stance].max():.1f} | {dist[~stance].max():.1f} | "
            f"{int(np.sum(dist > 10.0))} of {len(dist)} | {kappa:.0f} | {rep.min_branch_gap * 1e3:.1f} | "
            f"{math.degrees(rep.min_knee):.1f} | {rep.min_reach_margin * 1e3:.1f} | {path.length:.3f} |")  # fmt: skip


def walk(reference: str, name: str) -> str:
    gains = FieldGains.named(name)
    cfg = LoopConfig(gains=gains, patient=PatientModel(effort=0.0), q0=(math.radians(170.0), math.radians(25.0)),
                     history_seconds=29.0, path=PathChoice(reference=reference))  # type: ignore[arg-type]  # fmt: skip
    loop = build_loop(cfg, clock=FakeClock())
    loop.run_for(28.0)
    loop.step()
    cycles, history = loop.cycles.completed, loop.history()
    t = column(history, "t")
    after = t >= cycles[4].t_start
    q2 = np.degrees(column(history, "q")[after, 1])
    window = after & (t < cycles[7].t_start + cycles[7].duration)
    peak = float(np.abs(column(history, "tau_cmd")[t >= cycles[3].t_start]).max())
    stance = float(np.mean(column(history, "gait_phase")[(t >= cycles[3].t_start) & window] < FOOT_OFF["Free"]))
    knee = column(history, "q")[window, 1]
    reference_knee = inverse_kinematics(L1, L2, column(history, "p_d")[window])[:, 1]
    high = [_power_above_4_hz(x) for x in (knee, reference_knee, knee - reference_knee)]
    rms = " ".join(f"{c.rms_abs_d * 1e3:.2f}" for c in cycles[4:9])
    peak_d = max(c.peak_abs_d for c in cycles[4:9]) * 1e3
    return (f"| {reference} | {name} | {rms} | {peak_d:.1f} | {peak:.0f} | {q2.min():.1f} | {100 * stance:.1f} | "
            f"{high[0][0]:.0f} ({high[0][1]:.1e}) | {high[1][0]:.0f} | {high[2][0]:.0f} |")  # fmt: skip


def _power_above_4_hz(x: np.ndarray) -> tuple[float, float]:
    return power_above(x, 1e-3, 4.0)  # 1 kHz rows


def knee_band(reference: str, group: str) -> str:
    """The reference's knee against the normative mean ± 1 SD at the data's knots (``model.reference_knee``)."""
    report = knee_against_normative(build_path(PathChoice(speed_group=group, reference=reference), L1, L2), group)  # type: ignore[arg-type]
    z, at = report.largest
    outside = ", ".join(f"{p:.0f}" for p in report.outside_one_sd)
    return (f"| {reference} | {group} | {len(report.outside_one_sd)} of {len(report.cycle_pct)} ({outside}) | "
            f"{z:+.1f} SD at {at:.0f} % | {report.reference_deg[0]:.1f}° ({report.mean_deg[0]:.1f} ± "
            f"{report.sd_deg[0]:.1f}°) |")  # fmt: skip


def walked_ripple(reference: str) -> str:
    """The knee's power above 4 Hz of the reference walked exactly, 4 cycles at 42 steps/min."""
    path = build_path(PathChoice(reference=reference), L1, L2)  # type: ignore[arg-type]
    f = 42.0 / 120.0
    sigma = reference_walk.walk(path, f, 4.0 / f) % path.length
    knee = inverse_kinematics(L1, L2, np.array([path.point(x) for x in sigma]))[:, 1]
    power, share = _power_above_4_hz(knee)
    return f"| {reference} | {power:.0f} ({share:.1e}) |"


def demand(reference: str) -> str:
    """The reference's own peak torques for the Table 1 leg, the cadence at the 100 N·m limit, and the time to
    compute them (best of 3, after a first call that compiles nothing new: the path's kernels are built with it)."""
    path = build_path(PathChoice(reference=reference), L1, L2)  # type: ignore[arg-type]
    a = parameter_vector(LegParams())
    reference_torques(path, a)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        torques = reference_torques(path, a)
        times.append(time.perf_counter() - t0)
    peaks = " | ".join("{:.0f} / {:.0f}".format(*torques.peak(spm / 120.0)) for spm in (42, 51, 60))
    made_for = "none of its own" if path.highest_cadence is None else f"{120.0 * path.highest_cadence:.1f}"
    return (f"| {reference} | {peaks} | {120.0 * torques.highest_cadence(100.0):.1f} | {made_for} | "
            f"{1e3 * min(times):.0f} ms |")  # fmt: skip


def cadence_walk(spm: float) -> str:
    """The `natural` set on the whole step at ``spm`` steps/min: the commanded peak and how often the limit acts."""
    loop = build_loop(LoopConfig(gains=FieldGains.natural(spm), path=PathChoice(reference="whole_step"),
                                 history_seconds=30.0), clock=FakeClock())  # fmt: skip
    loop.run_for(28.0)
    h, cycles = loop.history(), loop.completed_cycles
    after = column(h, "t") >= cycles[3].t_start
    commanded, applied = np.abs(column(h, "tau_cmd")[after]), np.abs(column(h, "tau")[after])
    limited = float(np.mean(np.any(commanded > applied + 1e-9, axis=1)))
    rms = " ".join(f"{c.rms_abs_d * 1e3:.2f}" for c in cycles[4:9])
    return (f"| {spm:.0f} | {commanded.max():.0f} | {100 * limited:.2f} % | {rms} | "
            f"{np.mean([c.duration for c in cycles[3:6]]):.3f} s ({120.0 / spm:.3f}) |")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loop", action="store_true", help="also walk the Free path with natural timing (about 1 min)")
    args = ap.parse_args()
    print("| reference | group | heel strike [mm] | stance max [mm] | swing max [mm] | knots > 10 mm | max |κ| [1/m] "
          "| branch gap [mm] | min knee [°] | reach margin [mm] | L [m] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for reference in ("rounded", "whole_step"):
        for group in SPEED_GROUPS:
            print(geometry(reference, group))
    print()
    print(
        "| reference | group | knee knots outside the normative mean ± 1 SD [% cycle] | largest | at initial contact |"
    )
    print("|---|---|---|---|---|")
    for reference in ("whole_step", "rounded"):
        for group in SPEED_GROUPS:
            print(knee_band(reference, group))
    print()
    print("| reference, walked exactly at 42 steps/min | knee power above 4 Hz, 4 cycles (share) |")
    print("|---|---|")
    for reference in ("whole_step", "rounded"):
        print(walked_ripple(reference))
    print()
    print("| reference | peak τ hip / knee [N·m] at 42 steps/min | at 51 | at 60 | 100 N·m reached at [steps/min] "
          "| highest cadence it was made for (c² κ ≤ 12.5 m/s²) [steps/min] | time to compute |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for reference in ("whole_step", "rounded"):
        print(demand(reference))
    if args.loop:
        print()
        print("| reference | gains | RMS |d| cycles 5–9 [mm] | peak |d| [mm] | peak τ after cycle 3 [N·m] "
              "| min knee, cycles 5+ [°] | stance [%] | knee power > 4 Hz (share) | its reference's "
              "| knee − reference |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|---|---|")
        for reference, name in (("rounded", "default"), ("rounded", "natural"), ("whole_step", "natural")):
            print(walk(reference, name))
        print()
        print("| steps/min (`natural`, whole step) | commanded peak after cycle 3 [N·m] | ticks limited "
              "| RMS |d| cycles 5–9 [mm] | cycles 4–6 (1/f) |")  # fmt: skip
        print("|---|---|---|---|---|")
        for spm in (42.0, 48.0, 51.0):  # the whole step refuses a cadence above 51.3 steps/min
            print(cadence_walk(spm))


if __name__ == "__main__":
    main()
