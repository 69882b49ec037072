"""Assist-as-needed figures: robot and patient work against effort, and a patient faster than the field.

Run: ``python benchmarks/bench_assist.py`` (about 1 min). Every run goes through ``ControlLoop``
with the simulated patient on a fast clock, â(0) = 0; cycles 3 and later are averaged.
"""

from __future__ import annotations

import numpy as np

from exoffc_core import FieldGains, GaitPath
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.sim.patient import PatientModel


def steady(mode: str, seconds: float = 20.0, **patient) -> dict[str, float]:
    loop = build_loop(LoopConfig(patient=PatientModel(**patient), mode=mode, history_seconds=2.0), clock=FakeClock())
    loop.run_for(seconds)
    cycles = loop.completed_cycles[3:]
    return {
        "cycle_s": float(np.mean([c.duration for c in cycles])),
        "rms_mm": float(np.mean([c.rms_abs_d for c in cycles]) * 1e3),
        "robot_J": float(np.mean([c.robot_positive_work_total for c in cycles])),
        "patient_J": float(np.mean([c.patient_positive_work_total for c in cycles])),
        "ratio": float(np.mean([c.assistance_ratio for c in cycles])),
        "in_tunnel": float(np.mean([c.fraction_in_tunnel for c in cycles])),
    }


def main() -> None:
    for mode in ("field_only", "adaptive"):
        print(f"\nmode {mode}: effort → robot and patient positive work per cycle")
        print("  effort  robot+ [J]  patient+ [J]  assistance ratio  RMS |d| [mm]")
        for effort in (0.0, 0.25, 0.5, 0.75, 1.0):
            r = steady(mode, effort=effort)
            print(
                f"  {effort * 100:5.0f}%  {r['robot_J']:10.2f}  {r['patient_J']:12.2f}  "
                f"{r['ratio']:16.2f}  {r['rms_mm']:12.1f}"
            )
    cycle = GaitPath.normative().length / FieldGains().free_speed
    print(
        f"\npatient 20 % faster than the field's free speed "
        f"(own cycle {cycle / 1.2:.2f} s against {cycle:.2f} s), 100 % effort"
    )
    print("  mode        patient   cycle [s]  RMS |d| [mm]  robot+ [J]  in tunnel")
    for mode in ("field_only", "adaptive"):
        for label, own in (("matched", None), ("20% fast", cycle / 1.2)):
            r = steady(mode, seconds=25.0, effort=1.0, cycle_time=own)
            print(
                f"  {mode:10s}  {label:8s}  {r['cycle_s']:9.2f}  {r['rms_mm']:12.1f}  {r['robot_J']:10.2f}  "
                f"{r['in_tunnel'] * 100:8.0f}%"
            )


if __name__ == "__main__":
    main()
