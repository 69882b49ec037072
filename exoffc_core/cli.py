"""Command line: ``exoffc simulate`` (headless closed-loop study).

Degrees appear only here, at the edge (``--q0-deg``); everything inside is SI and radians.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .errors import ExoffcError
from .gains import FieldGains
from .gait_path import GaitPath
from .leg_model import LegModel, LegParams
from .results import SimulationResult
from .simulation import simulate_continuous, simulate_sampled

EXPLICIT_GAINS = {
    "K_ft": ("tangential_push", "K_ft [N]"),
    "K_dt": ("tangential_damping", "K_dt [N·s/m]"),
    "K_dn": ("normal_damping", "K_dn [N·s/m]"),
    "D_t": ("tunnel_half_width", "D_t [m]"),
    "D_n": ("normal_scale", "D_n [m]"),
    "n": ("normal_exponent", "n (odd)"),
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="exoffc", description="Adaptive assist-as-needed force-field control.")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="run a headless closed-loop simulation, write a CSV and print a summary")
    s.add_argument("--q0-deg", nargs=2, type=float, default=(170.0, 25.0), metavar=("Q1", "Q2"),
                   help="start pose: thigh from the upward vertical, knee flexion [deg] (default 170 25)")
    s.add_argument("--duration", type=float, default=30.0, help="simulated time [s] (default 30)")
    s.add_argument("--gains", default=None, help="named gain set: default, paper (= paper-fig6), paper-fig5")
    for key, (_, label) in EXPLICIT_GAINS.items():
        s.add_argument(f"--{key.replace('_', '-')}", dest=key, type=int if key == "n" else float, help=f"override {label}")
    s.add_argument("--mode", default="adaptive", choices=("adaptive", "known", "field_only", "none"))
    s.add_argument("--kind", default=None, choices=("sampled", "continuous"),
                   help="simulation kind (default: the gain set's own study)")
    s.add_argument("--omega-zero", action="store_true", help="use the paper's Ω = 0 path-frame form")
    s.add_argument("--rate-hz", type=float, default=1000.0, help="controller rate of the sampled loop [Hz]")
    s.add_argument("--torque-limit", type=float, default=100.0, help="per-joint torque limit of the sampled loop [N·m]")
    s.add_argument("--speed-group", default="Free", help="normative speed group of the path")
    s.add_argument("--raw-path", action="store_true", help="use the raw normative path (not regularized)")
    s.add_argument("--thigh-length", type=float, default=LegParams().thigh_length, help="l1 [m]")
    s.add_argument("--shank-length", type=float, default=LegParams().shank_length, help="l2 [m]")
    s.add_argument("--out", type=Path, default=Path("simulation.csv"), help="CSV to write (default simulation.csv)")
    s.add_argument("--plot", type=Path, default=None, help="PNG of the paper's Fig. 6–8 (needs matplotlib)")
    return p


def _gains(args: argparse.Namespace) -> FieldGains:
    gains = FieldGains.named(args.gains) if args.gains else FieldGains()
    change = {field: getattr(args, key) for key, (field, _) in EXPLICIT_GAINS.items() if getattr(args, key) is not None}
    return gains.replace(name=f"{gains.name}+custom", **change) if change else gains


def run_simulate(args: argparse.Namespace) -> tuple[SimulationResult, GaitPath]:
    """Build the leg, path and gains from ``args``, run the chosen simulation kind; the result and its path."""
    params = LegParams(thigh_length=args.thigh_length, shank_length=args.shank_length)
    leg = LegModel(params)
    path = GaitPath.normative(
        leg.l1, leg.l2, speed_group=args.speed_group, **({"regularization": None} if args.raw_path else {})
    )
    gains = _gains(args)
    kind = args.kind or gains.study
    q0 = np.radians(np.asarray(args.q0_deg, dtype=float))
    if not (math.isfinite(args.duration) and 0 < args.duration <= 3600):
        raise ExoffcError(f"--duration must be in (0, 3600] s, got {args.duration}")
    if not (math.isfinite(args.rate_hz) and 10.0 <= args.rate_hz <= 100_000.0):
        raise ExoffcError(f"--rate-hz must be in [10, 100000] Hz, got {args.rate_hz}")
    if not (math.isfinite(args.torque_limit) and args.torque_limit > 0):
        raise ExoffcError(f"--torque-limit must be a positive torque [N·m], got {args.torque_limit}")
    common = {"mode": args.mode, "exact_frame": not args.omega_zero}
    if kind == "continuous":
        return simulate_continuous(leg, path, gains, q0, args.duration, method="BDF", **common), path
    result = simulate_sampled(
        leg, path, gains, q0, args.duration, rate_hz=args.rate_hz, torque_limit=args.torque_limit, **common
    )
    return result, path


def format_summary(result: SimulationResult) -> str:
    """The printed summary: d(0), final |d|, RMS d over the last cycle, cycle time, peak |τ| per joint."""
    s = result.summary()
    return "\n".join(
        [
            f"d(0)                     {s['d0_m'] * 1000:8.2f} mm",
            f"final |d|                {s['final_abs_d_m'] * 1000:8.2f} mm",
            f"RMS d over last cycle    {s['rms_d_last_cycle_m'] * 1000:8.2f} mm",
            f"cycle time (last)        {s['cycle_time_s']:8.2f} s   ({int(s['cycles_completed'])} cycles completed)",
            f"peak |tau| hip / knee    {s['peak_tau1_Nm']:8.1f} / {s['peak_tau2_Nm']:.1f} N·m applied, "
            f"{s['peak_tau1_cmd_Nm']:.1f} / {s['peak_tau2_cmd_Nm']:.1f} N·m commanded",
            f"torque limit engaged     {s['limited_s'] * 1000:8.0f} ms",
        ]
    )


def plot_figures(result: SimulationResult, path: GaitPath, out: Path) -> None:
    """The paper's Fig. 6 (desired path and foot trace) and Fig. 7–8 (q1, q2 over time) in one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    ref = path.sample(600)
    ax[0].plot(ref[:, 0], ref[:, 1], "b-", lw=1.5, label="desired path")
    ax[0].plot(result.foot[:, 0], result.foot[:, 1], "r-", lw=0.6, label="foot")
    ax[0].set(xlabel="x [m]", ylabel="y [m]", title="Fig. 6: path and foot trace", aspect="equal")
    ax[0].legend(loc="lower left", fontsize=8)
    for k, name in ((1, "q1 (thigh)"), (2, "q2 (knee)")):
        ax[k].plot(result.t, np.degrees(result.q[:, k - 1]), "k-", lw=0.8)
        ax[k].set(xlabel="t [s]", ylabel=f"{name} [deg]", title=f"Fig. {6 + k}: {name}")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        result, path = run_simulate(args)
    except (ExoffcError, ValidationError, KeyError) as exc:
        print(f"exoffc simulate: error: {exc}", file=sys.stderr)
        return 2
    result.write_csv(args.out)
    print(format_summary(result))
    print(f"wrote {args.out}")
    if args.plot is not None:
        try:
            plot_figures(result, path, args.plot)
            print(f"wrote {args.plot}")
        except ImportError:
            print("matplotlib is not installed (pip install 'exoffc[plot]'); no plot drawn", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
