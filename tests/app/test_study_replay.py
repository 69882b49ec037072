"""Replaying a patient of a population study in the dashboard (``exoffc_app.logic.study_replay``), on a real
small study.

The study is made by the sweep itself (``sweep_runner.run_sweep`` + ``sweep_report.write_study``):
4 patients × 2 gain sets × 2 s, with limits and a path that are not the defaults. A replay rebuilds
the session (a fake restart captures the ``LoopConfig``) as the study ran that patient, and that
configuration, run as the dashboard's single-leg loop, gives the row's figures again. Names come
from the directory listing only; malformed files, bad selections, a viewer and hardware are refused
with a reason and no restart.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from blocking import returns_within
from stand_ins import edit, fake_status

from exoffc_app.logic.session import Session
from exoffc_app.logic.study_replay import StudyReplay, figures_text
from exoffc_core.control.gains import FieldGains
from exoffc_core.errors import ExoffcError
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.safety.supervise import SafetyLimits
from exoffc_core.studies.population import PopulationSpec, sample_patient
from exoffc_core.studies.report import read_rows, summarize, write_study
from exoffc_core.studies.runner import run_sweep
from exoffc_core.studies.sweep import SweepSpec, gain_grid

HOLDER, VIEWER = 1, 2


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    """A study written by the sweep (once per module; tests copy it)."""
    spec = SweepSpec(
        population=PopulationSpec(size=4, seed=3),
        gain_sets=gain_grid(FieldGains(), {"K_ft": [20.0, 30.0]}),
        duration=2.0, window=1.0,
        safety=SafetyLimits(torque_limit=(60.0, 40.0)), path=PathChoice(scaling=0.95),
    )  # fmt: skip
    rows = run_sweep(spec, workers=1)
    return write_study(tmp_path_factory.mktemp("made") / "study", spec, rows, summarize(spec, rows))


class FakeLoop:
    """A loop client that only answers "status" (with a status the test may change)."""

    def __init__(self) -> None:
        self.status = fake_status()

    def query(self, name: str, *args, timeout: float = 5.0) -> object:
        assert name == "status"
        return self.status


@dataclasses.dataclass
class Rig:
    root: Path
    loop: FakeLoop
    session: Session
    replay: StudyReplay
    restarts: list[LoopConfig]
    fail: Exception | None = None


@pytest.fixture
def rig(tmp_path: Path, made: Path) -> Rig:
    root = tmp_path / "studies"
    root.mkdir()
    shutil.copytree(made, root / "alpha")
    loop = FakeLoop()
    session = Session(loop)  # type: ignore[arg-type]
    session.connect(HOLDER)
    session.connect(VIEWER)
    restarts: list[LoopConfig] = []
    base = LoopConfig(history_seconds=20.0, realtime_priority=50, a_hat0=(0.1,) * 8, start_paused=True)
    r = Rig(root, loop, session, None, restarts)  # type: ignore[arg-type]

    def restart(config: LoopConfig) -> None:
        if r.fail is not None:
            raise r.fail
        restarts.append(config)

    r.replay = StudyReplay(session, root, restart, lambda: base)
    return r


def spec_of(rig: Rig, name: str = "alpha") -> SweepSpec:
    return SweepSpec.model_validate_json((rig.root / name / "sweep.json").read_text())


def row_of(rig: Rig, label: str, index: int, name: str = "alpha") -> dict[str, str]:
    return next(
        r for r in read_rows(rig.root / name / "rows.csv") if r["gain_set"] == label and r["patient"] == str(index)
    )


# -- the directory --------------------------------------------------------------------------------
def test_studies_lists_only_subdirectories_with_a_valid_sweep_json(rig: Rig, tmp_path: Path, made: Path) -> None:
    shutil.copytree(made, rig.root / "beta")
    (rig.root / "broken").mkdir()
    (rig.root / "broken" / "sweep.json").write_text("{not json")
    (rig.root / "empty").mkdir()
    shutil.copytree(made, rig.root / ".hidden")
    (rig.root / "file.json").write_text((made / "sweep.json").read_text())
    outside = tmp_path / "outside"
    shutil.copytree(made, outside)
    os.symlink(outside, rig.root / "escape")
    assert rig.replay.studies() == ["alpha", "beta"]


def test_load_reads_the_spec_and_every_row(rig: Rig) -> None:
    loaded = rig.replay.load("alpha")
    assert loaded.outcome.ok and loaded.study is not None
    study = loaded.study
    # SafetyLimits holds numpy arrays privately, so SweepSpec's == raises: compare the data.
    assert study.spec.model_dump() == spec_of(rig).model_dump()
    assert study.gain_labels == ("default: K_ft=20", "default: K_ft=30")
    assert study.size == 4 and len(study.rows) == 8
    assert study.row("default: K_ft=30", 3) == row_of(rig, "default: K_ft=30", 3)


@pytest.mark.parametrize("name", ["..", ".", "", "../studies/alpha", "alpha/..", "alpha/../alpha", "./alpha", "alpha/",
                                  "ALPHA", "escape", "/etc", "{abs}", "{abs}/alpha", None, 7])  # fmt: skip
def test_a_name_that_is_not_an_entry_of_the_listing_is_refused(rig: Rig, tmp_path: Path, made: Path, name) -> None:
    outside = tmp_path / "outside"
    shutil.copytree(made, outside)
    os.symlink(outside, rig.root / "escape")
    if isinstance(name, str):
        name = name.replace("{abs}", str(rig.root))
    loaded = rig.replay.load(name)
    assert not loaded.outcome.ok and loaded.study is None
    assert "is not a study in" in loaded.outcome.message and "['alpha']" in loaded.outcome.message
    assert not rig.replay.replay(HOLDER, name, "default: K_ft=20", 0).ok
    assert rig.restarts == []


def test_a_rows_file_linking_outside_the_directory_is_refused(rig: Rig, tmp_path: Path) -> None:
    outside = tmp_path / "rows.csv"
    shutil.move(rig.root / "alpha" / "rows.csv", outside)
    os.symlink(outside, rig.root / "alpha" / "rows.csv")
    loaded = rig.replay.load("alpha")
    assert not loaded.outcome.ok and "rows.csv" in loaded.outcome.message and "outside" in loaded.outcome.message


@pytest.mark.parametrize("damage, says", [
    (lambda d: (d / "sweep.json").write_text("{not json"), "sweep.json is not a valid study"),
    (lambda d: (d / "sweep.json").write_text('{"gain_sets": []}'), "sweep.json is not a valid study"),
    (lambda d: (d / "rows.csv").unlink(), "rows.csv is missing"),
    (lambda d: (d / "rows.csv").write_text(""), "rows.csv is malformed: no rows"),
    (lambda d: (d / "rows.csv").write_text("a,b\n1,2\n"), "rows.csv is malformed: no column"),
    (lambda d: (d / "rows.csv").write_text((d / "rows.csv").read_text().replace("default: K_ft=30", "other", 1)),
     "gain set 'other' is not one of"),
    (lambda d: (d / "rows.csv").write_bytes(b"\xff\xfe\x00garbage"), "rows.csv is malformed"),
])  # fmt: skip
def test_a_malformed_or_missing_file_is_refused_with_the_reason(rig: Rig, damage, says: str) -> None:
    damage(rig.root / "alpha")
    loaded = rig.replay.load("alpha")
    assert not loaded.outcome.ok and says in loaded.outcome.message
    outcome = rig.replay.replay(HOLDER, "alpha", "default: K_ft=20", 0)
    assert not outcome.ok and says in outcome.message
    assert rig.restarts == []


def test_a_changed_file_is_read_again(rig: Rig) -> None:
    assert rig.replay.load("alpha").outcome.ok
    (rig.root / "alpha" / "rows.csv").write_text("")
    assert not rig.replay.load("alpha").outcome.ok


# -- replay ---------------------------------------------------------------------------------------
def test_replay_rebuilds_the_session_as_the_study_ran_the_patient(rig: Rig) -> None:
    spec = spec_of(rig)
    outcome = rig.replay.replay(HOLDER, "alpha", "default: K_ft=30", 3)
    assert outcome.ok, outcome.message
    [config] = rig.restarts
    patient = sample_patient(spec.population, 3)
    assert config.patient == patient.model and config.q0 == patient.q0
    assert config.gains == spec.gain_sets[1].gains and config.gains.tangential_push == 30.0
    assert config.safety.model_dump() == spec.safety.model_dump() and config.safety_limits().torque_limit == (
        60.0,
        40.0,
    )
    assert config.path == spec.path and config.path_choice().scaling == 0.95
    assert config.rate_hz == spec.rate_hz
    # What the batched loop assumes: the simulated leg, adaptive from the default â, running from t = 0.
    assert config.hardware is None and config.mode == "adaptive" and config.a_hat0 is None
    assert not config.start_paused and config.ramp_seconds == LoopConfig().ramp_seconds
    assert config.progression is None and not config.start_progression  # the gain set has no schedule
    # The dashboard's own settings carry over.
    assert config.history_seconds == 20.0 and config.realtime_priority == 50
    row = row_of(rig, "default: K_ft=30", 3)
    lp = config.patient.leg_params()
    assert round(lp.thigh_length, 4) == float(row["thigh_length_m"])
    assert round(lp.shank_length, 4) == float(row["shank_length_m"])
    assert "replaying patient 3" in outcome.message and "The study found" in outcome.message
    assert rig.replay.last == outcome
    assert rig.session.local["base_P"] == spec.gain_sets[1].gains.adaptation.P.tolist()


def test_the_replayed_session_walks_as_the_study_found(rig: Rig) -> None:
    """The captured configuration, run as the dashboard's single-leg loop, gives the row's figures again."""
    spec = spec_of(rig)
    assert rig.replay.replay(HOLDER, "alpha", "default: K_ft=20", 1).ok
    loop = build_loop(rig.restarts[0], clock=FakeClock())
    loop.run_for(spec.duration)
    h = loop.history()
    assert len(h) == round(spec.duration * spec.rate_hz)
    d = column(h, "d")[-round(spec.window * spec.rate_hz) :]
    rms_mm = math.sqrt(np.mean(d[np.isfinite(d)] ** 2)) * 1e3
    peak = np.max(np.abs(column(h, "tau")), axis=0)
    row = row_of(rig, "default: K_ft=20", 1)
    assert rms_mm == pytest.approx(float(row["rms_abs_d_mm"]), rel=1e-9)
    np.testing.assert_allclose(peak, [float(row["peak_tau_hip_Nm"]), float(row["peak_tau_knee_Nm"])], atol=1e-6)


@pytest.mark.parametrize("index", [-1, 4, 1.5, "x", True, None, "1"])
def test_a_patient_number_outside_the_population_is_refused(rig: Rig, index) -> None:
    outcome = rig.replay.replay(HOLDER, "alpha", "default: K_ft=20", index)
    if index == "1":  # a whole number as text (what a text box gives) is a patient number
        assert outcome.ok
        return
    assert not outcome.ok and "patient number must be a whole number in 0–3" in outcome.message
    assert rig.restarts == []


def test_an_unknown_gain_set_is_refused_naming_the_ones_there_are(rig: Rig) -> None:
    outcome = rig.replay.replay(HOLDER, "alpha", "default: K_ft=25", 0)
    assert not outcome.ok and "'default: K_ft=25' is not in study 'alpha'" in outcome.message
    assert "default: K_ft=20" in outcome.message and rig.restarts == []


def test_a_viewer_cannot_replay(rig: Rig) -> None:
    outcome = rig.replay.replay(VIEWER, "alpha", "default: K_ft=20", 0)
    assert not outcome.ok and outcome.message.startswith("read-only: take control") and rig.restarts == []


@pytest.mark.parametrize("armed, says", [(True, "armed on hardware"), (False, "the session drives hardware")])
def test_no_replay_on_hardware_armed_or_not(rig: Rig, armed: bool, says: str) -> None:
    rig.loop.status = edit(rig.loop.status, source="hardware", armed=armed)
    outcome = rig.replay.replay(HOLDER, "alpha", "default: K_ft=20", 0)
    assert not outcome.ok and outcome.message.startswith(says) and rig.restarts == []


def test_a_study_at_another_rate_is_refused(rig: Rig) -> None:
    rig.session.rate_hz = 500.0
    outcome = rig.replay.replay(HOLDER, "alpha", "default: K_ft=20", 0)
    assert not outcome.ok and "ran at 1000 Hz; this dashboard runs at 500 Hz" in outcome.message


def test_a_row_the_sampler_no_longer_gives_is_refused(rig: Rig) -> None:
    path = rig.root / "alpha" / "rows.csv"
    row = row_of(rig, "default: K_ft=20", 2)
    text = path.read_text()
    assert text.count(row["thigh_length_m"]) >= 1
    path.write_text(text.replace(f",{row['thigh_length_m']},", ",0.5,"))
    outcome = rig.replay.replay(HOLDER, "alpha", "default: K_ft=20", 2)
    assert not outcome.ok and "thigh_length_m" in outcome.message and "run it again" in outcome.message


def test_a_failed_rebuild_says_so_and_keeps_the_session(rig: Rig) -> None:
    rig.fail = ExoffcError("the loop process did not start")
    outcome = rig.replay.replay(HOLDER, "alpha", "default: K_ft=20", 0)
    assert not outcome.ok and "could not be rebuilt: the loop process did not start" in outcome.message
    assert rig.session.local["P_scale"] == 1.0 and rig.replay.last == outcome


# -- the figures ----------------------------------------------------------------------------------
def test_row_text_shows_the_rows_figures(rig: Rig) -> None:
    row = row_of(rig, "default: K_ft=30", 0)
    text = rig.replay.row_text("alpha", "default: K_ft=30", 0)
    assert text.startswith("**Patient 0** of *alpha* under **default: K_ft=30**")
    assert f"RMS |d| **{float(row['rms_abs_d_mm']):.1f} mm** after convergence" in text
    assert f"peak torque hip {float(row['peak_tau_hip_Nm']):.1f} N·m" in text
    assert f"thigh {float(row['thigh_length_m']):.3f} m" in text
    assert (
        ("limits hit: **" + row["faults"].replace("|", ", ")) in text
        if row["limit_hit"] == "True"
        else "no limit hit" in text
    )
    assert "the last 1 s counted as converged" in text
    assert rig.replay.row_text("alpha", "nope", 0).startswith("❌ gain set 'nope'")


def test_figures_text_settled_latched_and_not_a_number() -> None:
    spec = SweepSpec(gain_sets=gain_grid(FieldGains(), {}), duration=30.0, window=10.0)
    study = type("S", (), {"name": "s", "spec": spec})()
    row = {"patient": "5", "gain_set": "default", "sex": "male", "settle_time_s": "8.125", "rms_abs_d_mm": "2.34",
           "in_tunnel_pct": "nan", "limit_hit": "True", "faults": "TORQUE_LIMIT|ROM_PAST", "latched": "ROM_PAST",
           "cycles": "9"}  # fmt: skip
    text = figures_text(study, row)  # type: ignore[arg-type]
    assert "RMS |d| **2.3 mm** after convergence, settled at 8.1 s, — in the tunnel" in text
    assert "limits hit: **TORQUE_LIMIT, ROM_PAST**; latched: **ROM_PAST**" in text
    assert "male, —, —; thigh —, shank —" in text  # missing columns show as —, not as an error


# -- exoffc serve --studies-dir -------------------------------------------------------------------
def test_serve_takes_a_studies_dir_and_refuses_one_that_is_not_a_directory(tmp_path: Path, capsys) -> None:
    from exoffc_app.main import parser, serve

    assert parser().parse_args(["serve"]).studies_dir is None  # the Dashboard then looks in the current directory
    args = parser().parse_args(["serve", "--studies-dir", str(tmp_path / "missing")])
    assert serve(args) == 2
    assert "--studies-dir" in capsys.readouterr().err


# -- files that are not what they claim (a FIFO, a huge field, a huge spec, a key twice) ---------------
def _fifo_instead(path: Path) -> None:
    path.unlink()
    os.mkfifo(path)


@pytest.mark.parametrize("damage, says", [
    (lambda d: _fifo_instead(d / "rows.csv"), "not a regular file (a FIFO)"),
    (lambda d: (d / "rows.csv").write_text("patient,gain_set,notes\n0,x," + "y" * 200_000 + "\n"),
     "after line 1: field larger than field limit"),
    (lambda d: _fifo_instead(d / "sweep.json"), "not a regular file (a FIFO)"),
    (lambda d: (d / "sweep.json").write_text((d / "sweep.json").read_text() + " " * (2 << 20)),
     "larger than the 1048576 bytes allowed"),
    (lambda d: (d / "sweep.json").write_text((d / "sweep.json").read_text().replace("{", '{"seed": 1, "seed": 2, ', 1)),
     "the key 'seed' appears twice"),
])  # fmt: skip
def test_a_fifo_a_huge_field_a_huge_spec_or_a_key_twice_is_refused_at_once_with_the_reason(
    rig: Rig, damage, says: str
) -> None:
    """A rows.csv field over csv's 128 KiB limit raised an uncaught csv.Error; a FIFO hung the reader; a 100 MB
    sweep.json was read whole on every listing (every browser connect); a key given twice was taken silently."""
    damage(rig.root / "alpha")
    loaded = returns_within(lambda: rig.replay.load("alpha"))
    assert not loaded.outcome.ok and says in loaded.outcome.message, loaded.outcome.message
    assert rig.restarts == []


def test_the_listing_skips_a_study_whose_spec_is_a_fifo_or_too_large_and_lists_the_rest(rig: Rig, made: Path) -> None:
    for name in ("fifo", "huge"):
        shutil.copytree(made, rig.root / name)
    _fifo_instead(rig.root / "fifo" / "sweep.json")
    (rig.root / "huge" / "sweep.json").write_text((made / "sweep.json").read_text() + " " * (100 << 20))
    assert returns_within(rig.replay.studies) == ["alpha"]
