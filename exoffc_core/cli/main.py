"""Command line: ``exoffc simulate`` (headless closed-loop study).

Degrees appear only here, at the edge (``--q0-deg``); everything inside is SI and radians.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from exoffc_core.cli.startup import announce_start
from exoffc_core.control.gains import CADENCE_RANGE_STEPS_PER_MIN, FieldGains, cycles_per_second, steps_per_minute
from exoffc_core.errors import ExoffcError
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.leg_model import LegModel, LegParams
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.model.reference_demand import ReferenceTorques, reference_torques
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.metrics import CycleMetrics
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.recording_file import RecordingPaths
from exoffc_core.runtime.telemetry import column
from exoffc_core.safety.supervise import SafetyLimits
from exoffc_core.sim.patient import PatientModel
from exoffc_core.sim.results import SimulationResult
from exoffc_core.sim.simulation import simulate_continuous, simulate_sampled

EXPLICIT_GAINS = {
    "K_ft": ("tangential_push", "K_ft [N]"),
    "K_dt": ("tangential_damping", "K_dt [N·s/m]"),
    "K_dn": ("normal_damping", "K_dn [N·s/m]"),
    "D_t": ("tunnel_half_width", "D_t [m]"),
    "D_n": ("normal_scale", "D_n [m]"),
    "n": ("normal_exponent", "n (odd)"),
}


def build_parser(extra: Callable[[Any], None] | None = None) -> argparse.ArgumentParser:
    """The command-line parser; ``extra(subparsers)`` may add commands (the dashboard adds ``serve``)."""
    p = argparse.ArgumentParser(prog="exoffc", description="Adaptive assist-as-needed force-field control.")
    sub = p.add_subparsers(dest="command", required=True)
    if extra is not None:
        extra(sub)
    s = sub.add_parser("simulate", help="run a headless closed-loop simulation, write a CSV and print a summary")
    s.add_argument(
        "--q0-deg",
        nargs=2,
        type=float,
        default=(170.0, 25.0),
        metavar=("Q1", "Q2"),
        help="start pose: thigh from the upward vertical, knee flexion [deg] (default 170 25)",
    )
    s.add_argument("--duration", type=float, default=30.0, help="simulated time [s] (default 30)")
    s.add_argument("--gains", default=None, help="named gain set: default, natural, paper (= paper-fig6), paper-fig5")
    s.add_argument(
        "--preset",
        default=None,
        help="a preset (its gains, path group and simulated patient; explicit options override)",
    )
    s.add_argument("--presets-dir", type=Path, default=None, help="preset directory (default: the shipped presets/)")
    for key, (_, label) in EXPLICIT_GAINS.items():
        s.add_argument(
            f"--{key.replace('_', '-')}", dest=key, type=int if key == "n" else float, help=f"override {label}"
        )
    timing = s.add_mutually_exclusive_group()
    timing.add_argument("--cadence", type=float, default=None, metavar="STEPS_PER_MIN",
                        help="natural timing at this cadence [steps/min]: the field follows the normative speed "
                        "profile (the natural set gives 42)")  # fmt: skip
    timing.add_argument("--constant-speed", action="store_true",
                        help="constant speed c = K_ft / K_dt (the paper's form)")  # fmt: skip
    s.add_argument("--mode", default="adaptive", choices=("adaptive", "known", "field_only", "none"))
    s.add_argument(
        "--kind",
        default=None,
        choices=("sampled", "continuous"),
        help="simulation kind (default: the gain set's own study)",
    )
    s.add_argument("--omega-zero", action="store_true", help="use the paper's Ω = 0 path-frame form")
    s.add_argument("--rate-hz", type=float, default=1000.0, help="controller rate of the sampled loop [Hz]")
    s.add_argument("--torque-limit", type=float, default=100.0, help="per-joint torque limit of the sampled loop [N·m]")
    s.add_argument("--speed-group", default="Free", help="normative speed group of the path")
    s.add_argument("--raw-path", action="store_true", help="use the raw normative path (not regularized)")
    s.add_argument(
        "--reference", choices=("rounded", "whole_step"), default=None,
        help="how the path is made from the angles: rounded (version 1) or whole_step (version 2, the normative step "
        "kept, natural timing only; docs/path.md). Default: the preset's, else the one made for the run's timing",
    )  # fmt: skip
    s.add_argument("--thigh-length", type=float, default=LegParams().thigh_length, help="l1 [m]")
    s.add_argument("--shank-length", type=float, default=LegParams().shank_length, help="l2 [m]")
    pat = s.add_argument_group("simulated patient (sampled kind: the run goes through ControlLoop on a fast clock)")
    pat.add_argument("--effort-pct", type=float, default=0.0, help="voluntary effort, %% of the healthy gait torque")
    pat.add_argument("--patient-cycle-time", type=float, default=None, help="the patient's own gait cycle [s]")
    pat.add_argument("--knee-flexion-strength-pct", type=float, default=100.0, help="knee flexion strength kept [%%]")
    pat.add_argument("--hip-flexion-strength-pct", type=float, default=100.0, help="hip flexion strength kept [%%]")
    pat.add_argument(
        "--spasticity",
        nargs=2,
        type=float,
        default=(0.0, 0.0),
        metavar=("HIP", "KNEE"),
        help="velocity-dependent resistance [N·m·s/rad]",
    )
    pat.add_argument("--tremor-amplitude", type=float, default=0.0, help="tremor torque amplitude [N·m]")
    pat.add_argument("--passive-damping", type=float, default=0.0, help="passive joint damping [N·m·s/rad]")
    pat.add_argument("--sensor-noise-deg", type=float, default=0.0, help="joint angle sensor noise, std [deg]")
    pat.add_argument("--encoder-counts", type=int, default=None, help="encoder counts per revolution")
    pat.add_argument("--body-mass", type=float, default=None, help="patient body mass [kg] (de Leva 1996 segments)")
    pat.add_argument("--height", type=float, default=None, help="patient stature [m] (with --body-mass)")
    pat.add_argument("--sex", choices=("male", "female"), default="male", help="segment table (with --body-mass)")
    pat.add_argument("--seed", type=int, default=0, help="seed of the patient's noise")
    s.add_argument("--out", type=Path, default=Path("simulation.csv"), help="CSV to write (default simulation.csv)")
    s.add_argument("--plot", type=Path, default=None, help="PNG of the paper's Fig. 6–8 (needs matplotlib)")
    s.add_argument("--record", type=Path, default=None, metavar="DIR",
                   help="also record the session (every tick and the event log) as DIR/NAME.rows, .json and "
                        ".events.jsonl, which exoffc export reads (the run through the control loop only)")  # fmt: skip
    s.add_argument("--record-name", default="session", metavar="NAME", help="the recording's name (default session)")
    em = sub.add_parser("emulate", add_help=False,
                        help="run the simulated leg behind the hardware UDP protocol "
                             "(exoffc emulate --help)")  # fmt: skip
    em.add_argument("emulator_args", nargs=argparse.REMAINDER)
    pr = sub.add_parser("presets", help="list, show or validate patient presets")
    pr.add_argument("action", choices=("list", "show", "validate"))
    pr.add_argument("target", nargs="?", help="NAME for show, FILE for validate")
    pr.add_argument("--presets-dir", type=Path, default=None, help="preset directory (default: the shipped presets/)")
    from exoffc_core.cli.export import add_parser as add_export
    from exoffc_core.cli.report import add_parser as add_report
    from exoffc_core.cli.sweep import add_parser as add_sweep

    add_sweep(sub)
    add_export(sub)
    add_report(sub)
    return p


def _preset(args: argparse.Namespace):
    if getattr(args, "preset", None) is None:
        return None
    from exoffc_core.presets.store import PresetStore

    if args.gains:
        raise ExoffcError("--preset and --gains both give the gains: use one")
    return PresetStore(args.presets_dir).load(args.preset)


def _gains(args: argparse.Namespace) -> FieldGains:
    preset = _preset(args)
    gains = preset.gains if preset is not None else FieldGains.named(args.gains) if args.gains else FieldGains()
    change = {field: getattr(args, key) for key, (field, _) in EXPLICIT_GAINS.items() if getattr(args, key) is not None}
    if args.cadence is not None:
        lo, hi = CADENCE_RANGE_STEPS_PER_MIN
        if not (math.isfinite(args.cadence) and lo <= args.cadence <= hi):
            raise ExoffcError(f"--cadence must be in [{lo:g}, {hi:g}] steps/min, got {args.cadence}")
        change["cadence"] = cycles_per_second(args.cadence)
    elif args.constant_speed:
        change["cadence"] = None
    return gains.replace(name=f"{gains.name}+custom", **change) if change else gains


def _patient(args: argparse.Namespace) -> PatientModel:
    body = None
    if args.body_mass is not None or args.height is not None:
        if args.body_mass is None or args.height is None:
            raise ExoffcError("--body-mass and --height go together")
        body = Anthropometry(body_mass=args.body_mass, height=args.height, sex=args.sex)
    return PatientModel(
        effort=args.effort_pct / 100.0, cycle_time=args.patient_cycle_time,
        knee_flexion_strength=args.knee_flexion_strength_pct / 100.0,
        hip_flexion_strength=args.hip_flexion_strength_pct / 100.0, spasticity=tuple(args.spasticity),
        tremor_amplitude=args.tremor_amplitude, passive_damping=args.passive_damping,
        sensor_noise=math.radians(args.sensor_noise_deg), encoder_counts=args.encoder_counts,
        anthropometry=body, seed=args.seed,
    )  # fmt: skip


def _path_choice(args: argparse.Namespace, gains: FieldGains, preset_reference: str | None) -> PathChoice:
    """The path: ``--reference`` when given; else the preset's, unless it is the whole-step reference and the run is
    at constant speed; else the one made for the timing (whole step for natural timing, rounded for constant)."""
    reference = args.reference
    if reference is None and preset_reference is not None:
        reference = None if preset_reference == "whole_step" and not gains.natural_timing else preset_reference
    if reference is None:
        reference = "whole_step" if gains.natural_timing else "rounded"
    return PathChoice(speed_group=args.speed_group, reference=reference)


def _start_recording(loop: Any, directory: Path, name: str):
    """StartRecording into ``directory`` (made if missing), refused before the run if its files exist."""
    directory.mkdir(parents=True, exist_ok=True)
    taken = RecordingPaths.of(directory, name).existing()
    if taken:
        raise ExoffcError(f"{str(taken[0])!r} exists: a recording is never overwritten")
    return loop.submit(C.StartRecording(str(directory), name))


def _through_loop(args: argparse.Namespace, gains: FieldGains, patient: PatientModel, q0: np.ndarray,
                  choice: PathChoice):  # fmt: skip
    """The sampled run as the product runs it: ``ControlLoop`` with the simulated patient, on a fast clock."""
    cfg = LoopConfig(
        gains=gains, patient=patient, q0=(float(q0[0]), float(q0[1])), mode=args.mode, rate_hz=args.rate_hz,
        history_seconds=args.duration + 1.0, torque_limit=args.torque_limit, path=choice,
    )  # fmt: skip
    with announce_start("exoffc simulate", sys.stderr):
        loop = build_loop(cfg, clock=FakeClock())
    loop.controller.exact_frame = not args.omega_zero
    recording = _start_recording(loop, args.record, args.record_name) if args.record is not None else None
    loop.run_for(args.duration)
    loop.step()
    h = loop.history()
    if recording is not None:
        stopping = loop.submit(C.StopRecording())
        loop.step()  # the files are finished on a thread of their own, which the process waits for
        for done in (recording, stopping):
            if not done.result(0).accepted:
                raise ExoffcError(f"the recording: {done.result(0).reason}")

    def col(name):
        return column(h, name)

    result = SimulationResult(
        t=col("t"), q=col("q"), qd=col("qd"), foot=col("foot"), d=col("d"), s=col("s"), v_t=col("v_m")[:, 0],
        F_total=col("F_total"), tau=col("tau"), tau_cmd=col("tau_cmd"), a_hat=col("a_hat"),
        path_length=loop.controller.path.length,
    )  # fmt: skip
    return result, loop.controller.path, loop.completed_cycles


def format_cycles(cycles: list[CycleMetrics]) -> str:
    """Per-cycle metrics of the control loop, one line per cycle."""
    lines = [
        "cycle  start[s]  time[s]  RMS|d|[mm]  peak|d|[mm]  in tunnel  robot+ [J]  patient+ [J]  assist  |â−a|/|a|"
    ]
    for c in cycles:
        lines.append(
            f"{c.cycle:5d}  {c.t_start:8.2f}  {c.duration:7.2f}  {c.rms_abs_d * 1e3:10.2f}  {c.peak_abs_d * 1e3:11.2f}"
            f"  {c.fraction_in_tunnel * 100:8.1f}%  {c.robot_positive_work_total:10.2f}"
            f"  {c.patient_positive_work_total:12.2f}"
            f"  {c.assistance_ratio:6.2f}  {c.a_hat_error_relative:9.2f}"
        )
    return "\n".join(lines)


def run_simulate(
    args: argparse.Namespace, gains: FieldGains | None = None
) -> tuple[SimulationResult, GaitPath, list[CycleMetrics] | None, LegModel]:
    """Build the leg, path and gains from ``args`` (``gains``: those ``args`` give, already built) and run the chosen
    kind: the result, its path, (sampled kind, which runs through ``ControlLoop``) the loop's per-cycle metrics, and
    the leg simulated."""
    patient = _patient(args)
    preset = _preset(args)
    if preset is not None:
        if preset.simulated_patient is not None and patient == PatientModel():
            patient = preset.simulated_patient
        args.speed_group = preset.path.speed_group
        if patient.anthropometry is None:
            args.thigh_length, args.shank_length = preset.thigh_length, preset.shank_length
    if patient.anthropometry is not None:
        params = patient.leg_params()
    else:
        params = LegParams(thigh_length=args.thigh_length, shank_length=args.shank_length)
        patient = patient.model_copy(update={"anthropometry": None})
    leg = LegModel(params)
    gains = _gains(args) if gains is None else gains
    choice = _path_choice(args, gains, None if preset is None else preset.path.reference)
    if args.raw_path:
        path = GaitPath.normative(leg.l1, leg.l2, speed_group=args.speed_group, regularization=None)
    else:
        path = build_path(choice, leg.l1, leg.l2)
    kind = args.kind or gains.study
    q0 = np.radians(np.asarray(args.q0_deg, dtype=float))
    if not (math.isfinite(args.duration) and 0 < args.duration <= 3600):
        raise ExoffcError(f"--duration must be in (0, 3600] s, got {args.duration}")
    if not (math.isfinite(args.rate_hz) and 10.0 <= args.rate_hz <= 100_000.0):
        raise ExoffcError(f"--rate-hz must be in [10, 100000] Hz, got {args.rate_hz}")
    if not (math.isfinite(args.torque_limit) and args.torque_limit > 0):
        raise ExoffcError(f"--torque-limit must be a positive torque [N·m], got {args.torque_limit}")
    common = {"mode": args.mode, "exact_frame": not args.omega_zero}
    loop_run = not (args.raw_path or (params != LegParams() and patient.anthropometry is None)) and kind == "sampled"
    if not loop_run and patient != PatientModel(anthropometry=patient.anthropometry):
        raise ExoffcError(
            "the patient options need the sampled kind on the regularized path, with the patient's body given by "
            "--body-mass/--height (they run through the control loop); drop them or those other options"
        )
    if args.record is not None and not loop_run:
        raise ExoffcError("--record needs the run through the control loop (the sampled kind on the regularized path)")
    if kind == "continuous":
        return simulate_continuous(leg, path, gains, q0, args.duration, method="BDF", **common), path, None, leg
    if not loop_run:
        # The loop builds the regularized path for the patient's own body; a raw path or other
        # measured lengths without a body run the core's sampled simulation (passive patient).
        limits = SafetyLimits(torque_limit=(args.torque_limit, args.torque_limit))
        with announce_start("exoffc simulate", sys.stderr):  # a run of one tick compiles its kernels (or loads them)
            simulate_sampled(leg, path, gains, q0, 0.0, rate_hz=args.rate_hz, safety_limits=limits, **common)
        result = simulate_sampled(leg, path, gains, q0, args.duration, rate_hz=args.rate_hz, safety_limits=limits,
                                  **common)  # fmt: skip
        return result, path, None, leg
    result, path, cycles = _through_loop(args, gains, patient, q0, choice)
    return result, path, cycles, leg


def format_timing(gains: FieldGains, path: GaitPath) -> str:
    """The field's timing: natural at a cadence, or constant speed, with the gait cycle it sets (and with natural
    timing the highest cadence the path was made for, where it has one: ``GaitPath.highest_cadence``)."""
    cycle = gains.cycle_time(path.length)
    if gains.steps_per_min is not None:
        text = f"timing                   natural, {gains.steps_per_min:.0f} steps/min (gait cycle {cycle:.2f} s)"
        if path.highest_cadence is None:
            return text
        return f"{text}; this path was made for up to {steps_per_minute(path.highest_cadence):.1f} steps/min"
    return f"timing                   constant speed c = {gains.free_speed:.3f} m/s (gait cycle {cycle:.2f} s)"


def format_reference_torque(demand: ReferenceTorques, cadence: float, torque_limit: float) -> str:
    """What the reference asks of the actuators at ``cadence`` [cycles/s] (``model.reference_demand``), and the
    cadence at which it would reach ``torque_limit`` [N·m]."""
    hip, knee = demand.peak(cadence)
    highest = steps_per_minute(demand.highest_cadence(torque_limit))
    over = " (over it: the loop limits the torque at the tight turn)" if max(hip, knee) > torque_limit else ""
    return (f"reference torque         hip {hip:.0f} N·m, knee {knee:.0f} N·m at its peak (the leg simulated, on the "
            f"path at this cadence); the {torque_limit:g} N·m limit is reached at {highest:.0f} steps/min"
            + over)  # fmt: skip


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
        + ([f"SAFETY FAULT (zero torque from then on): {result.fault}"] if result.fault else [])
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


def presets_command(args: argparse.Namespace) -> int:
    """``exoffc presets list | show NAME | validate FILE``."""
    from exoffc_core.presets.schema import PresetError, dump_preset, parse_preset
    from exoffc_core.presets.store import PresetStore, read_user_file

    try:
        if args.action == "validate":
            if not args.target:
                raise PresetError("validate needs a FILE")
            path = Path(args.target)
            preset = parse_preset(read_user_file(path, str(path)), str(path))
            print(
                f"{path}: valid preset (schema {preset.schema_version}) for {preset.patient_id} ({preset.display_name})"
            )
            return 0
        store = PresetStore(args.presets_dir)
        if args.action == "list":
            for name in store.names():
                try:
                    p = store.load(name)
                    learned = "learned â" if p.learned is not None else "no learned â"
                    print(
                        f"{name:24s} {p.display_name}  [{p.gains.study}, {learned}, "
                        f"modified {p.modified:%Y-%m-%d %H:%M}]"
                    )
                except PresetError as exc:
                    print(f"{name:24s} INVALID: {exc}")
            return 0
        if not args.target:
            raise PresetError("show needs a NAME")
        print(dump_preset(store.load(args.target)), end="")
        return 0
    except (PresetError, OSError) as exc:
        print(f"exoffc presets: error: {exc}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None, args: argparse.Namespace | None = None) -> int:
    if args is None:
        argv = sys.argv[1:] if argv is None else list(argv)
        if argv[:1] == ["emulate"]:  # its options are the emulator's own
            from exoffc_core.hardware.emulator.cli import main as emulate

            return emulate(argv[1:])
    args = build_parser().parse_args(argv) if args is None else args
    if args.command == "presets":
        return presets_command(args)
    if args.command == "emulate":
        from exoffc_core.hardware.emulator.cli import main as emulate

        return emulate(args.emulator_args)
    if args.command == "sweep":
        from exoffc_core.cli.sweep import run as sweep

        return sweep(args)
    if args.command == "export":
        from exoffc_core.cli.export import run as export

        return export(args)
    if args.command == "report":
        from exoffc_core.cli.report import run as report

        return report(args)
    try:
        gains = _gains(args)
        result, path, cycles, leg = run_simulate(args, gains)
    except (ExoffcError, ValidationError, KeyError) as exc:
        print(f"exoffc simulate: error: {exc}", file=sys.stderr)
        return 2
    result.write_csv(args.out)
    if cycles is not None:
        print(format_cycles(cycles))
    print(format_summary(result))
    print(format_timing(gains, path))
    if gains.cadence is not None:
        print(format_reference_torque(reference_torques(path, leg.theta), gains.cadence, args.torque_limit))
    print(f"path                     {path.source}")
    print(f"wrote {args.out}")
    if args.record is not None:
        print(f"recorded {args.record / (args.record_name + '.rows')} (its sidecar .json, its events .events.jsonl)")
    if args.plot is not None:
        try:
            plot_figures(result, path, args.plot)
            print(f"wrote {args.plot}")
        except ImportError:
            print("matplotlib is not installed (pip install 'exoffc[plot]'); no plot drawn", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
