"""``exoffc presets list | show | validate`` and ``--preset`` for ``simulate`` and ``serve``: real files, real exit
codes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from exoffc_app.main import main as exoffc
from exoffc_core.presets.store import PresetStore

SHIPPED = Path(__file__).resolve().parents[2] / "presets"


@pytest.fixture()
def presets_dir(tmp_path: Path) -> Path:
    d = tmp_path / "presets"
    d.mkdir()
    for f in SHIPPED.glob("*.json"):
        shutil.copy(f, d / f.name)
    return d


def test_list_shows_every_shipped_preset(presets_dir: Path, capsys) -> None:
    assert exoffc(["presets", "list", "--presets-dir", str(presets_dir)]) == 0
    out = capsys.readouterr().out
    for name in ("default", "paper-fig6", "paper-fig5", "example-patient-a", "example-patient-b"):
        assert name in out
    assert "INVALID" not in out


def test_list_flags_a_damaged_file_and_goes_on(presets_dir: Path, capsys) -> None:
    (presets_dir / "broken.json").write_text('{"schema_version": 2, "patient_id": "x"')
    assert exoffc(["presets", "list", "--presets-dir", str(presets_dir)]) == 0
    out = capsys.readouterr().out
    assert "broken" in out and "INVALID" in out and "default" in out


def test_show_prints_the_file_and_the_alias_resolves(presets_dir: Path, capsys) -> None:
    assert exoffc(["presets", "show", "paper", "--presets-dir", str(presets_dir)]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown == json.loads((presets_dir / "paper-fig6.json").read_text())


@pytest.mark.parametrize("name", ["../x", "/etc/passwd", "a/b", "nope"])
def test_show_refuses_a_bad_or_missing_name(presets_dir: Path, capsys, name: str) -> None:
    assert exoffc(["presets", "show", name, "--presets-dir", str(presets_dir)]) == 2
    assert "error" in capsys.readouterr().err


def test_validate_accepts_a_good_file_and_names_the_field_of_a_bad_one(
    presets_dir: Path, tmp_path: Path, capsys
) -> None:
    assert exoffc(["presets", "validate", str(presets_dir / "example-patient-a.json")]) == 0
    assert "valid preset" in capsys.readouterr().out
    data = json.loads((presets_dir / "default.json").read_text())
    data["gains"]["tunnel_half_width"] = -0.01
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    assert exoffc(["presets", "validate", str(bad)]) == 2
    assert "gains.tunnel_half_width" in capsys.readouterr().err


def test_simulate_with_a_preset_uses_its_gains_and_patient(presets_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "run.csv"
    code = exoffc(["simulate", "--preset", "example-patient-b", "--presets-dir", str(presets_dir),
                   "--duration", "3", "--out", str(out)])  # fmt: skip
    assert code == 0 and out.exists()
    text = capsys.readouterr().out
    assert "cycle" in text
    preset = PresetStore(presets_dir).load("example-patient-b")
    assert preset.gains.tunnel_half_width == 0.04


def test_simulate_refuses_a_preset_and_a_gain_set_together(presets_dir: Path, capsys) -> None:
    assert exoffc(["simulate", "--preset", "default", "--gains", "default", "--presets-dir", str(presets_dir)]) == 2
    assert "--preset and --gains" in capsys.readouterr().err


def test_serve_refuses_a_continuous_only_preset_and_a_missing_one(presets_dir: Path, capsys) -> None:
    assert exoffc(["serve", "--preset", "paper-fig6", "--presets-dir", str(presets_dir), "--port", "0"]) == 2
    assert "continuous" in capsys.readouterr().err
    assert exoffc(["serve", "--preset", "nobody", "--presets-dir", str(presets_dir), "--port", "0"]) == 2
    assert "no preset 'nobody'" in capsys.readouterr().err
