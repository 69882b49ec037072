"""``exoffc simulate``: the headless CLI, run as a user would (a real subprocess, real files)."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from exoffc_core.sim.results import CSV_COLUMNS


def run_cli(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "exoffc_core.cli.main", "simulate", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_simulate_writes_csv_summary_and_figures(tmp_path):
    out, fig = tmp_path / "run.csv", tmp_path / "fig.png"
    proc = run_cli("--q0-deg", "180", "35", "--duration", "6", "--out", str(out), "--plot", str(fig), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for label in ("d(0)", "final |d|", "RMS d over last cycle", "cycle time", "peak |tau|"):
        assert label in proc.stdout
    d0_mm = float(proc.stdout.split("d(0)")[1].split("mm")[0])
    assert 30.0 < d0_mm < 45.0  # (180°, 35°) starts ~37 mm inside the loop
    with open(out) as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    data = np.array(rows[1:], dtype=float)
    assert data.shape == (6001, len(CSV_COLUMNS))
    np.testing.assert_allclose(np.diff(data[:, 0]), 0.001, atol=1e-9)
    assert np.all(np.isfinite(data))
    assert fig.stat().st_size > 10_000 and fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_on_the_raw_path_runs_through_the_supervisor_and_prints_its_fault(tmp_path):
    """The raw path runs the core's ``simulate_sampled``: without torque (mode none) the knee swings into
    hyperextension, the supervisor latches ROM_PAST and the summary says so; the CSV holds the run."""
    out = tmp_path / "raw.csv"
    proc = run_cli("--raw-path", "--mode", "none", "--duration", "1", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "SAFETY FAULT (zero torque from then on)" in proc.stdout and "knee ROM_PAST" in proc.stdout, proc.stdout
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape[0] == 1001 and np.all(data[:, CSV_COLUMNS.index("tau1_Nm")] == 0.0)


def test_simulate_continuous_paper_gains(tmp_path):
    out = tmp_path / "paper.csv"
    proc = run_cli("--gains", "paper", "--duration", "2", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert abs(data[-1, CSV_COLUMNS.index("d_m")]) < abs(data[0, CSV_COLUMNS.index("d_m")]) / 3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--gains", "paper", "--kind", "sampled"), "continuous study only"),
        (("--gains", "nonsense"), "unknown gain set"),
        (("--n", "2"), "normal_exponent"),
        (("--D-t", "-0.01"), "tunnel_half_width"),
        (("--thigh-length", "0"), "thigh_length"),
        (("--duration", "-1"), "--duration"),
        (("--cadence", "500"), "--cadence must be in [12, 180] steps/min"),
        (("--cadence", "40", "--constant-speed"), "not allowed with argument"),
    ],
)
def test_simulate_rejects_bad_input_with_a_clear_error(tmp_path, args, message):
    duration = () if "--duration" in args else ("--duration", "0.1")
    proc = run_cli(*args, *duration, "--out", str(tmp_path / "x.csv"), cwd=tmp_path)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert not (tmp_path / "x.csv").exists()


def test_simulate_with_natural_timing_at_a_cadence(tmp_path):
    """--cadence 50: the loop's gait cycle is 2.4 s (within 3 % once walking) on the whole-step reference, made for
    natural timing up to 51.3 steps/min, and the summary says the timing, that bound and the path; a faster cadence is
    refused with the reason; the natural preset (whole step) runs at constant speed with --constant-speed on the
    rounded reference, and the whole step asked for at constant speed is refused."""
    out = tmp_path / "natural.csv"
    proc = run_cli("--cadence", "50", "--duration", "8", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert ("timing                   natural, 50 steps/min (gait cycle 2.40 s); this path was made for up to 51.3 "
            "steps/min") in proc.stdout  # fmt: skip
    # What the whole step asks at 50 steps/min, of the Table 1 leg: 113 N·m at the hip, over the 100 N·m limit
    # (reached at 48 steps/min; tests/model/test_reference_demand.py derives it independently).
    assert "reference torque         hip 113 N·m, knee 13 N·m at its peak" in proc.stdout, proc.stdout
    assert "the 100 N·m limit is reached at 48 steps/min (over it:" in proc.stdout
    assert "regularized (whole step)" in proc.stdout
    rows = [line.split() for line in proc.stdout.splitlines() if line.strip()[:1].isdigit() and len(line.split()) >= 9]
    durations = [float(r[2]) for r in rows[1:]]
    assert len(durations) >= 2 and all(abs(d / 2.4 - 1.0) <= 0.03 for d in durations), proc.stdout
    proc = run_cli("--cadence", "60", "--duration", "0.5", "--out", str(tmp_path / "faster.csv"), cwd=tmp_path)
    assert proc.returncode == 2 and not (tmp_path / "faster.csv").exists()
    assert "cadence 60.0 steps/min is above the 51.3 steps/min this reference was made for" in proc.stderr
    proc = run_cli("--preset", "natural", "--constant-speed", "--duration", "0.5", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "constant speed c = 0.500 m/s" in proc.stdout
    assert "regularized\n" in proc.stdout and "whole step" not in proc.stdout
    proc = run_cli("--reference", "whole_step", "--duration", "0.5", "--out", str(out), cwd=tmp_path)
    assert proc.returncode != 0 and "made for natural timing" in proc.stderr, proc.stderr


@pytest.mark.slow
def test_simulate_with_a_patient_runs_through_the_loop_and_prints_cycles(tmp_path):
    out = tmp_path / "patient.csv"
    proc = run_cli(
        "--duration", "6.5", "--effort-pct", "60", "--body-mass", "62", "--height", "1.65", "--sex", "female",
        "--knee-flexion-strength-pct", "40", "--encoder-counts", "65536", "--out", str(out), cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    header = next(line for line in proc.stdout.splitlines() if line.startswith("cycle"))
    assert "robot+" in header and "patient+" in header and "assist" in header
    rows = [line.split() for line in proc.stdout.splitlines() if line.strip()[:1].isdigit() and len(line.split()) >= 9]
    assert len(rows) >= 2, proc.stdout
    assert all(float(r[7]) > 0 for r in rows), "the patient does positive work at 60 % effort"
    q1 = np.loadtxt(out, delimiter=",", skiprows=1)[:, 1]
    # encoder quantization shows in the recorded angles: multiples of 2π/65536
    steps = np.round(q1 / (2 * np.pi / 65536))
    np.testing.assert_allclose(q1, steps * 2 * np.pi / 65536, atol=1e-12)


def test_patient_options_are_refused_where_they_would_be_ignored(tmp_path):
    proc = run_cli(
        "--gains", "paper", "--effort-pct", "50", "--duration", "0.1", "--out", str(tmp_path / "x.csv"), cwd=tmp_path
    )
    assert proc.returncode == 2 and "patient options need the sampled kind" in proc.stderr


@pytest.mark.slow
def test_simulate_on_a_cold_cache_says_it_compiles_and_how_long_it_took(tmp_path):
    """An empty numba cache (a machine's first run): the loop compiles before its first tick, and stderr says
    so (then every 2 s that it still does), and how long it took; the summary on stdout is unchanged."""
    import os

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    proc = subprocess.run([sys.executable, "-m", "exoffc_core.cli.main", "simulate", "--duration", "0.5",
                           "--out", str(tmp_path / "run.csv")], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600, env=env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "exoffc simulate: starting the control loop" in proc.stderr
    ready = float(proc.stderr.split("control loop ready in ")[1].split(" s")[0])
    ticks = proc.stderr.count("still compiling the control loop")
    # One line per 2 s waited, never early (a busy machine or a compile holding the GIL only delays them).
    assert ticks <= int(ready // 2.0), proc.stderr
    assert ticks >= 1 or ready < 6.0, proc.stderr
    assert "final |d|" in proc.stdout and "starting" not in proc.stdout
    print(f"\ncold compile of the loop: {ready:.1f} s")


@pytest.mark.slow
def test_simulate_records_the_session_for_exoffc_export(tmp_path):
    """``--record DIR``: the run through the loop is also a recording (real files, real processes), which
    ``exoffc export`` turns into a C3D file; a second run into the same name is refused before it runs."""
    import ezc3d

    from exoffc_core.runtime.recording_file import load_recording

    r = run_cli("--duration", "7", "--cadence", "42", "--record", "rec", "--out", "sim.csv", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "recorded rec/session.rows" in r.stdout
    rec = load_recording(tmp_path / "rec" / "session.json")
    assert rec.meta["stopped_wall"] is not None and rec.meta["dropped_rows"] == 0
    assert len(rec.rows) >= 7000 and rec.settings["gains"]["cadence"] == pytest.approx(0.35)
    with open(tmp_path / "sim.csv") as fh:
        assert sum(1 for _ in fh) - 1 == 7001  # the simulation's own CSV, beside it
    e = subprocess.run([sys.executable, "-m", "exoffc_core.cli.main", "export", "rec", "--format", "c3d"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert e.returncode == 0, e.stderr
    c = ezc3d.c3d(str(tmp_path / "rec" / "session.c3d"))
    assert c["data"]["points"].shape[2] == len(rec.rows) // 10
    again = run_cli("--duration", "7", "--record", "rec", "--out", "sim2.csv", cwd=tmp_path)
    assert again.returncode == 2 and "never overwritten" in again.stderr
    assert not (tmp_path / "sim2.csv").exists()
