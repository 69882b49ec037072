"""Progressive assistance and catch cycles on the simulated patient: the figures of docs/loop.md and the README's.

Run: ``python benchmarks/bench_progression.py [--plot docs/progression.png]`` (about 2 min; the plot needs
matplotlib). Adaptive mode, the default targets, the patient entrained (the default K_e), on a fast clock:

- **effort rising** 20 → 80 % over 10 minutes of loop time (5 points every 50 s) with progressive assistance on,
  for the ``natural`` set on the whole step (the ``natural`` preset; the plot) and the default set on the rounded
  reference: the field level and the robot's positive work every 50 s, the longest run of cycles above the RMS
  target;
- **catch cycles** every 10 cycles at 30 % for patients at 0, 50 and 100 % effort (the default set, progressive
  assistance off): the catch cycles' RMS and peak |d| beside the ordinary cycles'.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from exoffc_core.control.gains import FieldGains
from exoffc_core.control.progression import ProgressionSettings
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.catch_cycles import CatchSettings
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.sim.patient import PatientModel

STEP_S = 50.0
EFFORTS = np.linspace(0.2, 0.8, 13)


def effort_ramp(settings: ProgressionSettings | None = None, gains_name: str = "natural") -> dict:
    """The 10-minute run: per-cycle figures and the level, effort and robot work (mean of the cycles that ended in
    it) at each 50 s (default targets if None). Natural timing on the whole step, constant speed on the rounded
    reference."""
    settings = settings if settings is not None else ProgressionSettings()
    gains = FieldGains.named(gains_name)
    path = PathChoice(reference="whole_step" if gains.natural_timing else "rounded")
    config = LoopConfig(gains=gains, path=path, patient=PatientModel(effort=0.2), history_seconds=2.0)
    loop = build_loop(config, clock=FakeClock())
    loop.run_for(5.0)
    loop.submit(C.StartProgression(settings))
    marks = []
    for k, effort in enumerate(EFFORTS):
        if k:
            loop.submit(C.SetPatient(PatientModel(effort=float(effort))))
        loop.run_for(STEP_S)
        recent = [c.robot_positive_work_total for c in loop.completed_cycles if c.t_start >= loop.loop_time - STEP_S]
        marks.append((loop.loop_time, float(effort), loop.status().progression.level, float(np.mean(recent))))
    cycles = loop.completed_cycles
    return {"cycles": cycles, "marks": marks, "steps": loop.status().progression.steps, "gains": gains_name}


def catch_table(efforts=(0.0, 0.5, 1.0), seconds: float = 150.0) -> list[dict]:
    rows = []
    for effort in efforts:
        loop = build_loop(LoopConfig(patient=PatientModel(effort=effort), history_seconds=2.0), clock=FakeClock())
        loop.run_for(10.0)
        loop.submit(C.StartCatchCycles(CatchSettings()))
        loop.run_for(seconds)
        cycles = [c for c in loop.completed_cycles if c.cycle >= 3]
        caught = [c for c in cycles if c.catch]
        ordinary = [c for c in cycles if not c.catch and c.field_level > 0.999]
        results = loop.status().catch.results
        rows.append({
            "effort": effort, "catches": len(caught), "aborted": sum(r["aborted"] for r in results),
            "fault": loop.fault,
            "catch_rms_mm": 1e3 * np.mean([c.rms_abs_d for c in caught]) if caught else np.nan,
            "catch_peak_mm": 1e3 * np.max([c.peak_abs_d for c in caught]) if caught else np.nan,
            "ordinary_rms_mm": 1e3 * np.mean([c.rms_abs_d for c in ordinary]),
            "ordinary_peak_mm": 1e3 * np.max([c.peak_abs_d for c in ordinary]),
        })  # fmt: skip
    return rows


def longest_run(flags) -> int:
    run = longest = 0
    for f in flags:
        run = run + 1 if f else 0
        longest = max(longest, run)
    return longest


def plot(ramp: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cycles = ramp["cycles"]
    t = np.array([c.t_start + c.duration for c in cycles]) / 60.0
    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 5.6), sharex=True)
    a.plot(t, [100 * c.field_level for c in cycles], "b-", lw=1.6, label="field level [%] (cycle mean)")
    te = np.concatenate([[5.0 / 60.0], [m[0] / 60.0 for m in ramp["marks"]]])
    a.step(te, np.concatenate([[20.0], [100 * m[1] for m in ramp["marks"]]]), "g--", where="pre", lw=1.2,
           label="patient effort [%]")  # fmt: skip
    a.axhline(20.0, color="grey", lw=0.8, ls=":", label="floor (20 %)")
    a.set_ylabel("%")
    a.set_ylim(0, 105)
    a.legend(loc="center right", fontsize=8)
    a.set_title(f"Progressive assistance ({ramp['gains']} set), simulated patient, effort 20 → 80 % over 10 min")
    b.plot(t, [1e3 * c.rms_abs_d for c in cycles], "k-", lw=0.8, label="RMS |d| per cycle [mm]")
    b.axhline(4.0, color="r", lw=0.8, ls=":", label="RMS target (4 mm)")
    b.set_ylabel("mm")
    b.set_xlabel("loop time [min]")
    w = b.twinx()
    w.plot(t, [c.robot_positive_work_total for c in cycles], color="#ff8c00", lw=0.8, label="robot work [J]")
    w.set_ylabel("robot positive work per cycle [J]", color="#ff8c00")
    b.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plot", type=Path, default=None, help="PNG of the effort-rising run (needs matplotlib)")
    args = parser.parse_args()
    ramps = {name: effort_ramp(gains_name=name) for name in ("natural", "default")}
    for name, ramp in ramps.items():
        cycles = ramp["cycles"]
        print(f"Progressive assistance, effort 20 → 80 % over 10 min (adaptive, the {name} set, default targets, "
              "entrained)")  # fmt: skip
        print("| loop time [s] | effort | field level | robot work per cycle [J] |\n|---|---|---|---|")
        for t, effort, level, work in ramp["marks"]:
            print(f"| {t:.0f} | {100 * effort:.0f} % | {100 * level:.0f} % | {work:.1f} |")
        off = [c.rms_abs_d > ProgressionSettings().rms_target for c in cycles[3:]]
        work = [c.robot_positive_work_total for c in cycles]
        print(f"steps: {len(ramp['steps'])}; lowest level {100 * min(s['level'] for s in ramp['steps']):.0f} %; "
              f"longest run above the RMS target: {longest_run(off)} cycles; robot work, cycles 3–22 "
              f"{np.mean(work[3:23]):.1f} J → last 20 {np.mean(work[-20:]):.1f} J\n")  # fmt: skip
    print("\nCatch cycles every 10 cycles at 30 % (abort past 15 mm), 150 s each, progressive assistance off")
    print("| effort | catch cycles (aborted) | catch RMS / peak \\|d\\| | ordinary RMS / peak \\|d\\| | fault |")
    print("|---|---|---|---|---|")
    for r in catch_table():
        print(f"| {100 * r['effort']:.0f} % | {r['catches']} ({r['aborted']}) | {r['catch_rms_mm']:.1f} / "
              f"{r['catch_peak_mm']:.1f} mm | {r['ordinary_rms_mm']:.1f} / {r['ordinary_peak_mm']:.1f} mm | "
              f"{r['fault'] or 'none'} |")  # fmt: skip
    if args.plot is not None:
        plot(ramps["natural"], args.plot)


if __name__ == "__main__":
    main()
