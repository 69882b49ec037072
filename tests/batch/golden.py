"""Golden runs: what the loops compute today, kept as regression data for moving the law to one place.

Once the single-leg loop and the batched loop call the same compiled kernels, single-versus-batch
equality alone proves little (one implementation agrees with itself). These runs, recorded from the
code before that move (the numpy batch layer and the single-leg modules, which agree to 1e-9), are
what the moved law must still compute:

- ``batch``: ``run_batch`` on the twenty random legs of ``test_batch_loop`` (low limits: TORQUE_LIMIT
  and RATE_LIMIT engage, one leg latches ROM_PAST, two start with the knee nearly straight), 1 s.
- ``single``: ``ControlLoop`` on a fake clock driving ``SimulatedLeg`` for five of those legs
  (Table 1, a walking impaired patient, the one past its range, the two nearly straight), 1 s.
- ``sampled``: ``simulate_sampled`` of the Table 1 leg on the default path and gains from (170°, 25°),
  3 s, adaptive, through the supervisor with its default limits (re-recorded when it moved from the
  controller's own 100 N·m limit to the supervisor: see ``MANIFEST.json``).
- ``cycles``: per-cycle metrics of four legs over 30 s of ``run_batch``.

Record (only when the law changes on purpose, saying so in the commit)::

    .venv/bin/python tests/batch/golden.py                      # every run
    .venv/bin/python tests/batch/golden.py sampled --why "..."  # some runs; the manifest says why

It writes ``tests/batch/golden/<name>.npz`` and ``MANIFEST.json`` (the commit, versions and sizes). A change of
behaviour that moves a few elements on purpose replaces only those, keeping the original recording elsewhere;
the manifest's ``edits`` lists them and why.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

from exoffc_core.control.gains import FieldGains

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "golden"
SINGLE_LEGS = (0, 2, 7, 11, 15)
"""Table 1; a walking patient (effort, weak knee, spasticity); past its hip range; knee at 4°; knee at 2°."""
SINGLE_COLUMNS = ("t", "q", "qd", "foot", "d", "s", "F_total", "F", "tau", "tau_cmd", "tau_patient", "a_hat",
                  "arm_scale", "faults", "latched")  # fmt: skip
"""Telemetry columns kept (not the wall-clock ones: period, compute, speed factor)."""
CYCLE_LEGS = (0, 2, 4, 9)
EVERY = 4
"""Ticks between kept samples: a change anywhere shows at the next kept one (the runs are closed loops)."""
SECONDS, SAMPLED_SECONDS, CYCLE_SECONDS = 1.0, 3.0, 30.0


def run_batch_golden() -> dict[str, np.ndarray]:
    from test_batch_loop import random_batch

    from exoffc_core.batch.loop import run_batch

    r = run_batch(random_batch(), SECONDS, record_every=EVERY)
    return {"q": r.q, "tau": r.tau, "d": r.d, "a_hat": r.a_hat, "rms_abs_d": r.rms_abs_d, "peak_tau": r.peak_tau,
            "faults_seen": r.faults_seen, "latched": r.latched, "saturated_ticks": r.saturated_ticks}  # fmt: skip


def run_single_golden() -> dict[str, np.ndarray]:
    from test_batch_loop import random_batch, single_leg_history

    from exoffc_core.runtime.telemetry import column

    batch = random_batch()
    out: dict[str, np.ndarray] = {}
    for i in SINGLE_LEGS:
        h = single_leg_history(batch, i, SECONDS)
        out.update({f"leg{i}_{name}": column(h, name)[::EVERY] for name in SINGLE_COLUMNS})
        out[f"leg{i}_end"] = h[-1]  # the last row whole
    return out


def run_sampled_golden(gains: FieldGains | None = None) -> dict[str, np.ndarray]:
    """``gains``: the default set unless given (the negative control nudges one)."""
    from exoffc_core.model.gait_path import GaitPath
    from exoffc_core.model.leg_model import LegModel
    from exoffc_core.sim.simulation import simulate_sampled

    gains = FieldGains() if gains is None else gains
    r = simulate_sampled(LegModel(), GaitPath.normative(), gains, np.radians([170.0, 25.0]), SAMPLED_SECONDS)
    kept = {"t": r.t, "q": r.q, "qd": r.qd, "tau": r.tau, "tau_cmd": r.tau_cmd, "a_hat": r.a_hat, "d": r.d, "s": r.s}
    return {name: value[::EVERY] for name, value in kept.items()} | {"a_hat_end": r.a_hat[-1], "q_end": r.q[-1]}


def run_cycles_golden() -> dict[str, np.ndarray]:
    from test_batch_loop import random_batch

    from exoffc_core.batch.loop import run_batch

    r = run_batch(random_batch().select(CYCLE_LEGS), CYCLE_SECONDS, record_every=1000)
    # The figures recorded then; ``field_level``, added with progressive assistance, is 1 in every cycle of this run
    # (test_batch_loop checks it against the single-leg loop's).
    figures = {name: value for name, value in r.cycles._asdict().items() if name != "field_level"}
    return {f"cycles_{name}": np.asarray(value) for name, value in figures.items()} | {
        "rms_abs_d": r.rms_abs_d, "faults_seen": r.faults_seen, "a_hat_end": r.a_hat[-1]}  # fmt: skip


RUNS = {"batch": run_batch_golden, "single": run_single_golden, "sampled": run_sampled_golden,
        "cycles": run_cycles_golden}  # fmt: skip


def load(name: str) -> dict[str, np.ndarray]:
    with np.load(GOLDEN / f"{name}.npz") as data:
        return {k: data[k] for k in data.files}


def record(names: tuple[str, ...] = tuple(RUNS), why: str = "") -> None:
    """Record the runs ``names`` (all by default); the manifest keeps, per run, the commit it was recorded at
    and ``why`` (a re-recording of some runs keeps the others' entries)."""
    GOLDEN.mkdir(exist_ok=True)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    path = GOLDEN / "MANIFEST.json"
    old = json.loads(path.read_text()) if path.exists() and set(names) != set(RUNS) else {}
    manifest: dict = {"recorded_at_commit": old.get("recorded_at_commit", commit), "python": platform.python_version(),
                      "numpy": np.__version__, "machine": platform.machine(), "runs": old.get("runs", {}),
                      "rerecorded": old.get("rerecorded", {}), "edits": old.get("edits", [])}  # fmt: skip
    for name in names:
        arrays = RUNS[name]()
        np.savez_compressed(GOLDEN / f"{name}.npz", **arrays)
        manifest["runs"][name] = {k: "×".join(map(str, v.shape)) or "scalar" for k, v in arrays.items()}
        if old:
            manifest["rerecorded"][name] = {"at_commit": commit, "why": why}
        print(f"{name}: {len(arrays)} arrays, {(GOLDEN / f'{name}.npz').stat().st_size / 1e3:.0f} kB")
    path.write_text(json.dumps(manifest, indent=1, ensure_ascii=False) + "\n")


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    # python tests/batch/golden.py [run ...] [--why "the reason"]
    args = sys.argv[1:]
    reason = args[args.index("--why") + 1] if "--why" in args else ""
    chosen = tuple(a for i, a in enumerate(args) if a != "--why" and (i == 0 or args[i - 1] != "--why"))
    record(chosen or tuple(RUNS), reason)
