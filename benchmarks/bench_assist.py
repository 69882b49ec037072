"""Assist-as-needed figures: robot and patient work against effort, and a patient faster than the field.

Run: ``python benchmarks/bench_assist.py`` (about 2 min). Every run goes through ``ControlLoop``
with the simulated patient (entrained, the default K_e) on a fast clock, â(0) = 0; cycles 3 and later are
averaged. The adaptive rows (30 s, as ``tests/control/test_assist_as_needed.py``) come with the default forgetting
and without it (Γ = 0: Eq. 33), at constant speed (the default set, rounded reference) and with natural timing (the
``natural`` set on the whole step: the ``natural`` preset); the field-only rows run 20 s.
"""

from __future__ import annotations

import numpy as np

from exoffc_core import FieldGains, GaitPath
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.sim.patient import PatientModel


def steady(mode: str, seconds: float = 20.0, gains: FieldGains | None = None, **patient) -> dict[str, float]:
    gains = gains or FieldGains()
    path = PathChoice(reference="whole_step" if gains.natural_timing else "rounded")
    config = LoopConfig(gains=gains, patient=PatientModel(**patient), mode=mode, history_seconds=2.0, path=path)
    loop = build_loop(config, clock=FakeClock())
    loop.run_for(seconds)
    cycles = loop.completed_cycles[3:]
    return {
        "cycle_s": float(np.mean([c.duration for c in cycles])),
        "rms_mm": float(np.mean([c.rms_abs_d for c in cycles]) * 1e3),
        "rms5_mm": float(loop.completed_cycles[5].rms_abs_d * 1e3),
        "robot_J": float(np.mean([c.robot_positive_work_total for c in cycles])),
        "patient_J": float(np.mean([c.patient_positive_work_total for c in cycles])),
        "ratio": float(np.mean([c.assistance_ratio for c in cycles])),
        "in_tunnel": float(np.mean([c.fraction_in_tunnel for c in cycles])),
    }


def without_forgetting(gains: FieldGains) -> FieldGains:
    return gains.replace(adaptation=gains.adaptation.model_copy(update={"forgetting_rate": None}))


def main() -> None:
    runs = (
        ("field_only", "default", FieldGains()),
        ("adaptive", "default", FieldGains()),
        ("adaptive", "default, Γ = 0", without_forgetting(FieldGains())),
        ("adaptive", "natural", FieldGains.natural()),
        ("adaptive", "natural, Γ = 0", without_forgetting(FieldGains.natural())),
    )
    for mode, label, gains in runs:
        print(f"\nmode {mode}, gains {label}: effort → robot and patient positive work per cycle")
        print("  effort  robot+ [J]  patient+ [J]  assistance ratio  RMS |d| [mm]  cycle 5 [mm]")
        for effort in (0.0, 0.25, 0.5, 0.75, 1.0):
            r = steady(mode, seconds=30.0 if mode == "adaptive" else 20.0, gains=gains, effort=effort)
            print(
                f"  {effort * 100:5.0f}%  {r['robot_J']:10.2f}  {r['patient_J']:12.2f}  "
                f"{r['ratio']:16.2f}  {r['rms_mm']:12.2f}  {r['rms5_mm']:12.2f}"
            )
    cycle = GaitPath.normative().length / FieldGains().free_speed
    print(
        f"\npatient 20 % faster than the field's free speed "
        f"(own cycle {cycle / 1.2:.2f} s against {cycle:.2f} s), 100 % effort, free (K_e = 0) and entrained clock"
    )
    print("  mode        patient   K_e [1/s]  cycle [s]  RMS |d| [mm]  robot+ [J]  in tunnel")
    for mode in ("field_only", "adaptive"):
        for label, own in (("matched", None), ("20% fast", cycle / 1.2)):
            for ke in (0.0, PatientModel().entrainment):
                r = steady(mode, seconds=25.0, effort=1.0, cycle_time=own, entrainment=ke)
                print(
                    f"  {mode:10s}  {label:8s}  {ke:9.1f}  {r['cycle_s']:9.2f}  {r['rms_mm']:12.1f}  "
                    f"{r['robot_J']:10.2f}  {r['in_tunnel'] * 100:8.0f}%"
                )


if __name__ == "__main__":
    main()
