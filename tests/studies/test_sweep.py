"""``exoffc sweep``: a population × a gain grid, locally and on a Dask LocalCluster, with the same rows.

The study is small (12 patients, 2 gain sets, 4 s) so CI stays short; what is tested is what a
1000-patient study does too: chunks, worker processes, the cluster, the files, the progress bar.
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import FieldGains
from exoffc_core.errors import GainSetNotAllowed, InvalidParameter
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.presets.apply import preset_safety
from exoffc_core.presets.store import PresetStore
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.loop import ControlLoop
from exoffc_core.runtime.telemetry import column
from exoffc_core.sim.simulated_leg import SimulatedLeg
from exoffc_core.studies.population import PopulationSpec, sample_population
from exoffc_core.studies.report import read_rows, summarize
from exoffc_core.studies.runner import Progress, SweepError, run_sweep
from exoffc_core.studies.sweep import Chunk, SweepSpec, check_timings, gain_grid, run_chunk, settle_time

pytestmark = pytest.mark.slow

STUDY = ["--patients", "12", "--seed", "4", "--vary", "K_ft=20,40", "--duration", "4", "--window", "2",
         "--chunk-size", "5"]  # fmt: skip

SHIPPED = Path(__file__).resolve().parents[2] / "presets"


def exoffc(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "exoffc_app.main", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=Path(__file__).resolve().parents[2])  # fmt: skip


@pytest.fixture(scope="module")
def local_study(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("study") / "local"
    run = exoffc("sweep", *STUDY, "--workers", "2", "--out", str(out))
    assert run.returncode == 0, run.stderr
    assert "ETA" in run.stderr and "100.0 %" in run.stderr  # the progress bar, to its end
    assert "RMS|d| median [mm]" in run.stdout and f"wrote {out}/rows.csv (24 rows)" in run.stdout
    return out


def _numbers(rows: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        conv = {}
        for k, v in r.items():
            try:
                conv[k] = float(v)
            except ValueError:
                conv[k] = v
        out.append(conv)
    return out


def assert_same_rows(a: list[dict], b: list[dict], rtol: float = 1e-9) -> None:
    assert len(a) == len(b) and [list(r) for r in a] == [list(r) for r in b]
    for ra, rb in zip(_numbers(a), _numbers(b)):
        for k in ra:
            x, y = ra[k], rb[k]
            if isinstance(x, float) and isinstance(y, float):
                assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=rtol, abs=1e-12), (k, x, y)
            else:
                assert x == y, (k, x, y)


def test_the_study_writes_one_row_per_patient_and_gain_set_and_a_summary(local_study):
    rows = read_rows(local_study / "rows.csv")
    assert len(rows) == 24
    assert [r["gain_set"] for r in rows] == ["default: K_ft=20"] * 12 + ["default: K_ft=40"] * 12
    assert [int(r["patient"]) for r in rows] == list(range(12)) * 2
    spec = SweepSpec.model_validate_json((local_study / "sweep.json").read_text())
    assert spec.population.size == 12 and [g.gains.tangential_push for g in spec.gain_sets] == [20.0, 40.0]
    # the patient columns are the population's patients
    for r, p in zip(rows, sample_population(spec.population)):
        assert r["sex"] == p.sex and float(r["stature_m"]) == pytest.approx(p.stature, abs=1e-4)
    for r in _numbers(rows):
        assert 0.0 < r["rms_abs_d_mm"] < 100.0 and 0.0 <= r["peak_tau_hip_Nm"] <= 100.0
        assert 0.0 <= r["peak_tau_knee_Nm"] <= 100.0 and r["cycles"] >= 0
        assert r["limit_hit"] in ("True", "False") and 0.0 <= r["limited_pct"] <= 100.0
        if math.isfinite(r["settle_time_s"]):  # settled: within 20 % of its converged RMS |d| from then on
            assert 0.0 <= r["settle_time_s"] < 4.0
    summary = list(csv.DictReader(open(local_study / "summary.csv")))
    assert [s["gain_set"] for s in summary] == ["default: K_ft=20", "default: K_ft=40"]
    for s in summary:
        mine = [r for r in _numbers(rows) if r["gain_set"] == s["gain_set"]]
        assert int(s["patients"]) == 12
        assert float(s["rms_abs_d_mm_median"]) == pytest.approx(np.median([r["rms_abs_d_mm"] for r in mine]))
        assert int(s["limit_hit"]) == sum(r["limit_hit"] == "True" for r in mine)
    assert (local_study / "summary.txt").read_text().startswith("gain set")


def test_the_saved_spec_reruns_to_the_same_rows_on_one_worker(local_study, tmp_path):
    again = tmp_path / "again"
    run = exoffc("sweep", "--spec", str(local_study / "sweep.json"), "--workers", "1", "--quiet", "--out", str(again))
    assert run.returncode == 0, run.stderr
    assert "ETA" not in run.stderr
    assert_same_rows(read_rows(local_study / "rows.csv"), read_rows(again / "rows.csv"))


def test_the_same_study_on_a_dask_local_cluster_gives_the_same_rows(local_study, tmp_path):
    import distributed  # the cluster extra, part of the test extras

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:  # fmt: skip
        with distributed.Client(cluster) as client:
            out = tmp_path / "dask"
            run = exoffc("sweep", *STUDY, "--dask", cluster.scheduler_address, "--out", str(out))
            assert run.returncode == 0, run.stderr
            assert "Dask scheduler" in run.stderr and "ETA" in run.stderr
            # the chunks ran on the cluster's workers, not in the client
            assert client.run(lambda: "exoffc_core.batch.loop" in sys.modules) == {
                w: True for w in client.scheduler_info()["workers"]}  # fmt: skip
    assert_same_rows(read_rows(local_study / "rows.csv"), read_rows(out / "rows.csv"))


def test_an_unreachable_scheduler_is_a_clear_error_and_writes_nothing(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    out = tmp_path / "none"
    run = exoffc("sweep", *STUDY, "--dask", f"tcp://127.0.0.1:{port}", "--out", str(out), timeout=120)
    assert run.returncode == 1
    assert "cannot reach the Dask scheduler" in run.stderr
    assert not out.exists()


def test_an_existing_study_is_never_overwritten(tmp_path):
    out = tmp_path / "old"
    out.mkdir()
    (out / "rows.csv").write_text("precious\n")
    run = exoffc("sweep", *STUDY, "--out", str(out))
    assert run.returncode == 2 and "already exists" in run.stderr
    assert (out / "rows.csv").read_text() == "precious\n"


def test_a_study_from_a_preset_takes_its_gains_limits_and_path_and_is_labelled_by_its_name(tmp_path):
    """``--preset NAME``: the base gains, safety limits and path are the preset's (a crash here went unseen)."""
    out = tmp_path / "from-preset"
    run = exoffc("sweep", "--preset", "example-patient-a", "--patients", "2", "--duration", "0.5", "--window", "0.25",
                 "--vary", "K_ft=20", "--workers", "1", "--quiet", "--out", str(out))  # fmt: skip
    assert run.returncode == 0, run.stderr
    preset = PresetStore(SHIPPED).load("example-patient-a")
    spec = SweepSpec.model_validate_json((out / "sweep.json").read_text())
    assert [g.label for g in spec.gain_sets] == ["example-patient-a: K_ft=20"]
    assert spec.gain_sets[0].gains == preset.gains.replace(tangential_push=20.0)
    assert spec.path == preset.path and spec.safety == preset_safety(preset)


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--vary", "K_q=1,2"], "cannot vary ['K_q']"),
        (["--vary", "K_ft=ten"], "must be numbers"),
        (["--vary", "n=3"], "discrete-time check"),
        (["--vary", "K_ft=-5"], "tangential_push"),
        (["--patients", "0"], "size"),
        (["--duration", "1", "--window", "2", "--spec", "x.json"], "--spec gives the whole study"),
        (["--preset", "../../etc/passwd"], "preset"),
        (["--workers", "0"], "--workers must be ≥ 1"),
        (["--workers", "2", "--dask", "tcp://127.0.0.1:1"], "with --dask the cluster's workers"),
    ],
)
def test_bad_study_options_are_refused_with_the_reason(tmp_path, extra, words):
    run = exoffc("sweep", "--patients", "3", "--duration", "1", "--window", "1", *extra, "--out", str(tmp_path / "s"),
                 timeout=60)  # fmt: skip
    assert run.returncode == 2, run.stdout
    assert words in run.stderr
    assert not (tmp_path / "s").exists()


def small_spec(**kw) -> SweepSpec:
    base = {"population": PopulationSpec(size=6, seed=11), "gain_sets": gain_grid(FieldGains(), {"K_ft": [30.0]}),
            "duration": 3.0, "window": 1.5, "chunk_size": 6}  # fmt: skip
    return SweepSpec(**{**base, **kw})


def test_rows_do_not_depend_on_how_the_patients_are_chunked():
    whole = run_sweep(small_spec(), workers=1)
    pieces = run_sweep(small_spec(chunk_size=2), workers=1)
    assert_same_rows([{k: str(v) for k, v in r.items()} for r in whole],
                     [{k: str(v) for k, v in r.items()} for r in pieces])  # fmt: skip


def test_a_row_agrees_with_the_single_leg_loop_run_on_its_own():
    """Patient 2's row, against its own ``ControlLoop`` run and the metrics computed here from its telemetry."""
    spec = small_spec()
    row = run_chunk(spec, Chunk(0, 2, 3))[0]
    patient = sample_population(spec.population, [2])[0]
    gains = spec.gain_sets[0].gains
    lp = patient.model.leg_params()
    path = build_path(spec.path, lp.thigh_length, lp.shank_length)
    plant = SimulatedLeg(path, patient.model, spec.rate_hz, np.array(patient.q0),
                         default_cycle_time=path.length / gains.free_speed)  # fmt: skip
    loop = ControlLoop(plant, AdaptiveFFC(path, gains=gains, true_theta=plant.theta), rate_hz=spec.rate_hz,
                       clock=FakeClock(), safety_limits=spec.safety)  # fmt: skip
    loop.run_for(spec.duration)
    h = loop.history()
    t, d, tau = column(h, "t"), column(h, "d"), column(h, "tau")
    late = t >= spec.duration - spec.window - 1e-9
    rms_mm = math.sqrt(np.nanmean(d[late] ** 2)) * 1e3
    assert row["rms_abs_d_mm"] == pytest.approx(rms_mm, rel=1e-6)
    assert row["peak_tau_hip_Nm"] == pytest.approx(np.max(np.abs(tau[:, 0])), rel=1e-6)
    assert row["peak_tau_knee_Nm"] == pytest.approx(np.max(np.abs(tau[:, 1])), rel=1e-6)
    assert row["limit_hit"] == bool(np.any(column(h, "faults").astype(int) != 0))


def test_settle_time_is_the_start_of_the_first_cycle_after_which_every_cycle_stays_under():
    t0 = np.array([0.0, 2.0, 4.0, 6.0, 8.0, np.nan])
    assert settle_time(t0, np.array([9.0, 3.0, 1.0, 0.5, 0.4, np.nan]), 2.0) == 4.0
    assert settle_time(t0, np.array([1.0, 3.0, 1.0, 0.5, 0.4, np.nan]), 2.0) == 4.0  # a relapse resets it
    assert settle_time(t0, np.array([1.0, 1.0, 1.0, 0.5, 0.4, np.nan]), 2.0) == 0.0
    assert math.isnan(settle_time(t0, np.array([1.0, 1.0, 1.0, 0.5, 3.0, np.nan]), 2.0))  # not settled at the end
    assert math.isnan(settle_time(t0[:0], np.array([]), 2.0))  # no completed cycle


def test_summary_statistics_and_counts_per_gain_set():
    spec = small_spec(gain_sets=gain_grid(FieldGains(), {"K_ft": [30.0, 60.0]}))
    rows = [{"gain_set": spec.gain_sets[i % 2].label, "rms_abs_d_mm": float(i),
             "settle_time_s": math.nan if i < 4 else 1.0 * i,
             "in_tunnel_pct": 50.0, "assistance_ratio": 0.5, "peak_tau_hip_Nm": float(i), "peak_tau_knee_Nm": 2.0,
             "limit_hit": i == 1, "limited_pct": 0.1 * i,
             "latched": "NONE" if i != 3 else "VELOCITY"} for i in range(10)]  # fmt: skip
    first, second = summarize(spec, rows)
    assert first["patients"] == 5 and first["rms_abs_d_mm_median"] == 4.0  # 0 2 4 6 8
    assert first["settled_pct"] == 60.0 and first["settle_time_s_median"] == 6.0  # 4 6 8
    assert second["rms_abs_d_mm_p90"] == pytest.approx(np.percentile([1, 3, 5, 7, 9], 90))
    assert second["limit_hit"] == 1 and second["latched"] == 1 and first["latched"] == 0
    assert first["limited_pct_p95"] == pytest.approx(np.percentile([0.0, 0.2, 0.4, 0.6, 0.8], 95))


def test_progress_reports_the_fraction_and_an_eta():
    import io

    buf = io.StringIO()
    p = Progress(total=400, stream=buf, every=3600.0, width=10)
    p.update(100, "1/4 chunks", force=True)
    p.update(100, "throttled: not drawn")
    p.update(200, "4/4 chunks", force=True)
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("[##........]  25.0 %") and "ETA" in lines[0] and "1/4 chunks" in lines[0]
    assert len(lines) == 2 and lines[1].startswith("[##########] 100.0 %") and "ETA 00:00" in lines[1]
    assert p.line(30.0).endswith("00:30 elapsed, ETA 00:00")
    q = Progress(total=100, stream=io.StringIO())
    q.done = 25
    assert "00:10 elapsed, ETA 00:30" in q.line(10.0)


def test_a_failing_chunk_is_reported_not_swallowed(monkeypatch):
    import exoffc_core.studies.runner as runner

    def broken(spec, chunk, progress=None):
        raise FloatingPointError("boom in the plant")

    monkeypatch.setattr(runner, "run_chunk", broken)
    with pytest.raises(SweepError, match="FloatingPointError: boom in the plant"):
        run_sweep(small_spec(), workers=1)


def test_on_the_whole_step_a_cadence_some_patient_s_path_was_not_made_for_is_refused_before_anything_runs(
    monkeypatch, tmp_path
):
    """The whole step's highest cadence falls with leg length (51.3 steps/min for the Table 1 leg): over a population
    the least of its paths' bounds decides, before any chunk runs; in the CLI it is a bad option (exit 2)."""
    whole = PathChoice(reference="whole_step")
    paced = small_spec(gain_sets=gain_grid(FieldGains.natural(), {"cadence": [36.0, 46.0, 60.0]}), path=whole)
    import exoffc_core.studies.runner as runner

    monkeypatch.setattr(runner, "run_chunk", lambda *a: pytest.fail("a chunk ran"))
    with pytest.raises(GainSetNotAllowed, match=r"'natural: cadence=60'.*cadence 60.0 steps/min is above the"):
        run_sweep(paced, workers=1)
    check_timings(small_spec(gain_sets=gain_grid(FieldGains.natural(), {"cadence": [36.0, 46.0]}), path=whole))
    check_timings(small_spec(gain_sets=gain_grid(FieldGains(), {"cadence": [60.0]})))  # rounded: no limit of its own
    out = exoffc("sweep", "--preset", "natural", "--patients", "4", "--vary", "cadence=42,60", "--duration", "2",
                 "--window", "1", "--out", str(tmp_path / "study"))  # fmt: skip
    assert not (tmp_path / "study").exists()
    assert out.returncode == 2 and "above the" in out.stderr and "steps/min this reference was made for" in out.stderr


def test_a_grid_is_the_cartesian_product_and_checks_every_combination():
    grid = gain_grid(FieldGains(), {"K_ft": [10.0, 20.0], "D_t": [0.03, 0.05]})
    assert [g.label for g in grid] == ["default: K_ft=10, D_t=0.03", "default: K_ft=10, D_t=0.05",
                                       "default: K_ft=20, D_t=0.03", "default: K_ft=20, D_t=0.05"]  # fmt: skip
    assert [(g.gains.tangential_push, g.gains.tunnel_half_width) for g in grid][1] == (10.0, 0.05)
    assert gain_grid(FieldGains(), {})[0].label == "default"
    with pytest.raises(InvalidParameter, match="at least one value"):
        gain_grid(FieldGains(), {"K_ft": []})
    with pytest.raises(Exception, match="discrete-time check"):
        small_spec(gain_sets=gain_grid(FieldGains(), {"n": [3]}))
    paced = gain_grid(FieldGains(), {"cadence": [36.0, 60.0]})  # steps/min: natural timing at each
    assert [g.label for g in paced] == ["default: cadence=36", "default: cadence=60"]
    assert [g.gains.cadence for g in paced] == [pytest.approx(0.3), pytest.approx(0.5)]
    assert paced[1].gains.cycle_time(1.0) == pytest.approx(2.0)
    with pytest.raises(InvalidParameter, match="cadence"):
        gain_grid(FieldGains(), {"cadence": [500.0]})
    forgetting = gain_grid(FieldGains(), {"forgetting": [0.0, 0.3]})  # Γ: ρ [1/s] of a5–a8, a1–a4 kept
    assert [g.label for g in forgetting] == ["default: forgetting=0", "default: forgetting=0.3"]
    assert [g.gains.adaptation.forgetting_rate for g in forgetting] == [(0.0,) * 8, (0.0,) * 4 + (0.3,) * 4]
    assert forgetting[0].gains.replace(adaptation=FieldGains().adaptation) == FieldGains()
    with pytest.raises(InvalidParameter, match="forgetting_rate"):
        gain_grid(FieldGains(), {"forgetting": [2.0]})


def test_a_thousand_patient_study_runs_through_a_dask_local_cluster(tmp_path):
    """The issue's study size through a LocalCluster (2 s of loop time, not 30 s, to keep CI short):
    2000 rows, and its chunks equal to the same chunks run here in this process."""
    import distributed

    out = tmp_path / "thousand"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:  # fmt: skip
        run = exoffc("sweep", "--patients", "1000", "--vary", "K_ft=20,40", "--duration", "2", "--window", "1",
                     "--dask", cluster.scheduler_address, "--out", str(out), timeout=900)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "1000 patients × 2 gain sets × 2 s = 4,000,000 leg-steps in 8 chunks" in run.stderr
    assert run.stderr.count("ETA") >= 3  # the bar moved while the chunks ran
    rows = read_rows(out / "rows.csv")
    assert len(rows) == 2000
    spec = SweepSpec.model_validate_json((out / "sweep.json").read_text())
    here = run_chunk(spec, Chunk(1, 750, 1000))  # the last block under the second gain set
    assert_same_rows(rows[1750:], [{k: repr(v) if isinstance(v, float) else str(v) for k, v in r.items()}
                                   for r in here])  # fmt: skip
    sexes = [r["sex"] for r in rows[:1000]]
    assert 400 < sexes.count("female") < 600  # half women by default


def test_progressive_assistance_is_a_grid_axis_and_its_rows_say_what_it_did():
    """``progression=0,1`` × floors: off once, on per floor; the on rows of walking patients show the field level
    stepped down (steps, the level at the end, its mean over the window), the off rows the level at 100 %; the
    robot's work per cycle is in every row and the summary."""
    grid = gain_grid(FieldGains(), {"progression": [0, 1], "progression_floor": [0.3, 0.5]})
    assert [g.label for g in grid] == ["default: progression=0", "default: progression=1, progression_floor=0.3",
                                       "default: progression=1, progression_floor=0.5"]  # fmt: skip
    assert grid[0].progression is None and [g.progression.floor for g in grid[1:]] == [0.3, 0.5]
    assert gain_grid(FieldGains(), {"progression_step": [0.1]})[0].progression.step == 0.1, "a value turns it on"
    with pytest.raises(InvalidParameter, match="0 \\(off\\) or 1"):
        gain_grid(FieldGains(), {"progression": [2]})
    with pytest.raises(InvalidParameter, match="floor"):
        gain_grid(FieldGains(), {"progression_floor": [1.5]})
    with pytest.raises(ValueError, match="progression floor 0.1"):  # it would hold adaptation: refused before any run
        small_spec(gain_sets=gain_grid(FieldGains(), {"progression_floor": [0.1]}))
    population = PopulationSpec(size=4, seed=3, effort={"low": 0.5, "high": 0.9})
    spec = small_spec(population=population, gain_sets=grid[:2], duration=40.0, window=10.0, chunk_size=4)
    rows = run_sweep(spec, workers=1)
    off = [r for r in rows if r["gain_set"] == grid[0].label]
    on = [r for r in rows if r["gain_set"] == grid[1].label]
    assert all(r["progression"] is False and r["field_level_pct"] == 100.0 and r["progression_steps"] == 0
               and math.isnan(r["progression_floor"]) for r in off)  # fmt: skip
    assert all(r["progression"] is True and r["progression_floor"] == 0.3 for r in on)
    assert all(30.0 <= r["field_level_pct"] <= 100.0 for r in on)
    stepped = [r for r in on if r["progression_steps"] > 0]
    assert stepped, [(r["progression_steps"], r["rms_abs_d_mm"]) for r in on]
    assert all(r["field_level_pct"] < 100.0 and r["field_level_window_pct"] < 100.0 for r in stepped)
    assert all(math.isfinite(r["robot_work_J"]) and r["robot_work_J"] > 0.0 for r in rows)
    summary = summarize(spec, rows)
    assert summary[0]["field_level_pct_median"] == 100.0 and summary[1]["field_level_pct_median"] < 100.0
    assert math.isfinite(summary[1]["robot_work_J_median"])
