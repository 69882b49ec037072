"""Core benchmark: µs per controller step, µs per projection, wall s per simulated s, and the study figures.

Run: ``python benchmarks/bench_core.py`` (add ``--quick`` to skip the closed-loop study figures).
Timings are medians (and p99) over repeated calls on this machine; they are reported, never asserted.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from exoffc_core import (
    AdaptiveFFC,
    ControlSettings,
    FieldGains,
    GaitPath,
    LegModel,
    control_law,
    simulate_continuous,
    simulate_sampled,
)
from exoffc_core.model.kinematics import inverse_kinematics

START_POSES_DEG = [(170.0, 25.0), (180.0, 25.0), (180.0, 35.0)]


def per_call_us(fn, args_list, repeat: int = 3) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        for args in args_list:
            t0 = time.perf_counter()
            fn(*args)
            times.append(time.perf_counter() - t0)
    us = np.array(times) * 1e6
    return float(np.median(us)), float(np.percentile(us, 99))


def states_near_path(path: GaitPath, n: int, rng: np.random.Generator):
    out = []
    for s in rng.uniform(0, path.length, n):
        pr = path.project(path.point(s))
        xy = pr.point + rng.uniform(-0.01, 0.01) * pr.n
        q = inverse_kinematics(path.l1, path.l2, xy)
        out.append((q, rng.normal(size=2), s))
    return out


def bench_calls() -> None:
    rng = np.random.default_rng(0)
    leg = LegModel()
    path = GaitPath.normative()
    states = states_near_path(path, 2000, rng)
    settings = ControlSettings(path, FieldGains())
    a_hat = leg.theta.copy()
    med, p99 = per_call_us(lambda q, qd, s: control_law(q, qd, s, a_hat, settings), states)
    print(f"control_law (one controller evaluation)   {med:7.1f} µs median, {p99:7.1f} µs p99")
    ctrl = AdaptiveFFC(path, torque_limit=100.0)
    med, p99 = per_call_us(lambda q, qd, s: ctrl.step(q, qd, 0.001), states)
    print(f"AdaptiveFFC.step (law + limit + update)   {med:7.1f} µs median, {p99:7.1f} µs p99")
    feet = [(leg.foot(q), s) for q, _, s in states]
    med, p99 = per_call_us(lambda xy, s: path.track(xy, s + 0.001), feet)
    print(f"projection, tracked (warm start)          {med:7.1f} µs median, {p99:7.1f} µs p99")
    med, p99 = per_call_us(lambda xy, s: path.project(xy), feet)
    print(f"projection, global                        {med:7.1f} µs median, {p99:7.1f} µs p99")
    t0 = time.perf_counter()
    GaitPath.normative()
    print(f"building the regularized reference path   {(time.perf_counter() - t0) * 1e3:7.0f} ms")


def bench_simulations() -> None:
    leg, path = LegModel(), GaitPath.normative()
    q0 = np.radians(START_POSES_DEG[0])
    for label, fn, gains, duration in (
        ("sampled 1 kHz, default gains", simulate_sampled, FieldGains(), 10.0),
        ("continuous BDF, default gains", lambda *a: simulate_continuous(*a, method="BDF"), FieldGains(), 10.0),
        ("continuous BDF, paper gains", lambda *a: simulate_continuous(*a, method="BDF"), FieldGains.paper(), 40.0),
        ("continuous LSODA, paper gains", simulate_continuous, FieldGains.paper(), 40.0),
    ):
        t0 = time.perf_counter()
        fn(leg, path, gains, q0, duration)
        wall = time.perf_counter() - t0
        print(f"{label:32s} {wall / duration:6.3f} wall s per simulated s  ({duration:.0f} s simulated)")


def study_figures() -> None:
    leg, path = LegModel(), GaitPath.normative()
    rep = path.report
    print("\nReference path (Free speed, thigh from vertical, Table 1 lengths)")
    print(f"  length {path.length:.3f} m; min knee {np.degrees(rep.min_knee):.2f}° "
          f"(raw {np.degrees(rep.min_knee_raw):.2f}°); "
          f"max |κ| raw {rep.max_curvature_raw:.0f} 1/m; smoothing width {rep.smoothing_width * 1000:.1f} mm; "
          f"max deviation from raw {rep.max_deviation_from_raw * 1000:.1f} mm; "
          f"reach margin {rep.min_reach_margin * 1000:.1f} mm; "
          f"closest branches {rep.min_branch_gap * 1000:.1f} mm")  # fmt: skip
    print("\nPaper gains, continuous (BDF), â(0) = 0, 40 s")
    for pose in START_POSES_DEG:
        r = simulate_continuous(leg, path, FieldGains.paper(), np.radians(pose), 40.0, method="BDF", output_rate_hz=200)
        m1, m2, last = (r.t >= 10), (r.t >= 30), r.t >= 30
        print(f"  {pose}: d(0) {r.d[0] * 1e3:5.1f} mm; max|d| 10–40 s {np.max(np.abs(r.d[m1])) * 1e3:.2f} mm; "
              f"30–40 s {np.max(np.abs(r.d[m2])) * 1e3:.2f} mm; final |d| {abs(r.d[-1]) * 1e3:.3f} mm; "
              f"mean v_t 30–40 s {np.mean(r.v_t[last]):.4f} m/s (c = 0.045); "
              f"peak |τ| {np.max(np.abs(r.tau), axis=0).round(0)} N·m")  # fmt: skip
    print("\nDefault gains, sampled 1 kHz, â(0) = 0, 27 s (per-cycle RMS |d| in mm)")
    for pose in START_POSES_DEG:
        q0 = np.radians(pose)
        r = simulate_sampled(leg, path, FieldGains(), q0, 27.0)
        cyc = r.cycles()
        rms = [c["rms_d_m"] * 1e3 for c in cyc]
        fo = simulate_sampled(leg, path, FieldGains(), q0, 15.0, mode="field_only").cycles()
        ko = simulate_sampled(leg, path, FieldGains(), q0, 15.0, mode="known", exact_frame=False).cycles()
        kn = simulate_sampled(leg, path, FieldGains(), q0, 15.0, mode="known").cycles()
        s = r.summary()
        print(f"  {pose}: d(0) {s['d0_m'] * 1e3:.1f} mm; final |d| {s['final_abs_d_m'] * 1e3:.2f} mm; RMS per cycle "
              f"{np.round(rms, 2).tolist()}; cycle {cyc[-1]['duration_s']:.2f} s")  # fmt: skip
        print(f"      peak |τ_cmd| cycles 0–2 "
              f"{[round(max(c['peak_tau1_cmd_Nm'], c['peak_tau2_cmd_Nm']), 1) for c in cyc[:3]]} N·m, "
              f"after cycle 3: hip {max(c['peak_tau1_cmd_Nm'] for c in cyc[3:]):.1f}, "
              f"knee {max(c['peak_tau2_cmd_Nm'] for c in cyc[3:]):.1f} N·m; "
              f"torque limited per cycle {[round(c['limited_s'] * 1e3) for c in cyc[:4]]} ms")  # fmt: skip
        print(f"      steady RMS: adaptive {np.mean(rms[5:9]):.2f} mm, "
              f"known exact {np.mean([c['rms_d_m'] for c in kn[2:4]]) * 1e3:.2f}, "
              f"known Ω=0 {np.mean([c['rms_d_m'] for c in ko[2:4]]) * 1e3:.2f}, "
              f"field only {np.mean([c['rms_d_m'] for c in fo[2:4]]) * 1e3:.2f} mm")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--quick", action="store_true", help="timings only, no closed-loop study figures")
    args = p.parse_args()
    print(
        f"exoffc core benchmark on {platform.processor() or platform.machine()}, Python {platform.python_version()}\n"
    )
    bench_calls()
    print()
    bench_simulations()
    if not args.quick:
        study_figures()


if __name__ == "__main__":
    main()
