"""Files a user's preset directory may hold that are not presets: a FIFO, JSON nested 100 000 deep, an object
naming a key twice. Each is refused at once with a message naming it, nothing is overwritten, and a listing
goes on past it (real files, a real FIFO, the real command line)."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from blocking import WAIT, returns_within

from exoffc_core.presets.schema import Preset, PresetError, dump_preset
from exoffc_core.presets.store import PresetStore


def good_text() -> str:
    return dump_preset(Preset(patient_id="p1", display_name="Patient one"))


@pytest.fixture
def fifo_store(tmp_path: Path):
    store = PresetStore(tmp_path / "store")
    fifo = store.directory / "pipe.json"
    os.mkfifo(fifo)
    yield store, fifo
    # A reader still blocked on it (a failing test) returns once a writer opens and closes the FIFO.
    with contextlib.suppress(OSError):  # ENXIO: no reader is waiting
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))


def test_a_fifo_under_a_preset_name_is_refused_at_once_and_left_in_place(fifo_store) -> None:
    store, fifo = fifo_store
    with pytest.raises(PresetError, match=r"preset 'pipe'.*not a regular file \(a FIFO\)"):
        returns_within(lambda: store.load("pipe"))
    with pytest.raises(PresetError, match="FIFO"):
        returns_within(lambda: store.save("pipe", Preset(patient_id="p1", display_name="x"), must_exist=None))
    assert fifo.exists() and not fifo.is_file(), "the FIFO is neither read nor replaced"
    assert "pipe" not in store.names()


def test_a_fifo_as_a_change_log_is_refused_at_once(tmp_path: Path) -> None:
    store = PresetStore(tmp_path / "store")
    (store.directory / "p.json").write_text(good_text())
    os.mkfifo(store.directory / "p.history.jsonl")
    with pytest.raises(PresetError, match="history of 'p'.*FIFO"):
        returns_within(lambda: store.history("p"))


def test_json_nested_deeper_than_the_limit_is_refused_naming_the_depth(tmp_path: Path) -> None:
    """200 KB of '[' (100 000 levels) raised an uncaught RecursionError from the JSON parser."""
    store = PresetStore(tmp_path / "store")
    (store.directory / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(PresetError, match=r"preset 'deep'.*nested 100000 levels deep, more than the 64 allowed"):
        store.load("deep")
    # Brackets inside strings do not count (nor an escaped quote among them): notes of 100 brackets load.
    notes = "[{" * 50 + '\\"' + "]}" * 50
    text = good_text().replace('"notes": ""', f'"notes": "{notes}"')
    assert notes in text
    (store.directory / "brackets.json").write_text(text)
    assert store.load("brackets").notes == json.loads(f'"{notes}"')


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ('"patient_id": "p1",', '"patient_id": "p1", "patient_id": "p2",', "patient_id"),
        ('"tunnel_half_width": ', '"tunnel_half_width": 0.01, "tunnel_half_width": ', "tunnel_half_width"),
    ],
    ids=["top level", "inside gains"],
)
def test_a_key_given_twice_is_refused_naming_it(tmp_path: Path, old: str, new: str, key: str) -> None:
    """The parser kept the last of two values silently; in a preset that is a field someone set twice."""
    text = good_text()
    assert old in text
    store = PresetStore(tmp_path / "store")
    (store.directory / "twice.json").write_text(text.replace(old, new, 1))
    with pytest.raises(PresetError, match=rf"preset 'twice'.*the key '{key}' appears twice"):
        store.load("twice")


def exoffc(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "exoffc_core.cli.main", *args], capture_output=True, text=True,
                          timeout=WAIT)  # fmt: skip


def test_the_command_line_lists_past_bad_files_and_refuses_them_without_a_traceback(tmp_path: Path) -> None:
    d = tmp_path / "presets"
    d.mkdir()
    (d / "good.json").write_text(good_text())
    (d / "deep.json").write_text("{" * 100_000)
    (d / "twice.json").write_text(good_text().replace('"patient_id": "p1",', '"patient_id": "p1", "patient_id": "x",'))
    os.mkfifo(d / "pipe.json")
    listed = exoffc("presets", "list", "--presets-dir", str(d))
    assert listed.returncode == 0, listed.stderr
    lines = {line.split()[0]: line for line in listed.stdout.splitlines()}
    assert "INVALID" not in lines["good"]
    assert "INVALID" in lines["deep"] and "nested" in lines["deep"]
    assert "INVALID" in lines["twice"] and "appears twice" in lines["twice"]
    for args in (("show", "pipe", "--presets-dir", str(d)), ("validate", str(d / "pipe.json")),
                 ("validate", str(d / "deep.json"))):  # fmt: skip
        run = exoffc("presets", *args)
        assert run.returncode == 2, (args, run.stdout, run.stderr)
        assert run.stderr.startswith("exoffc presets: error:") and "Traceback" not in run.stderr, run.stderr
    assert (d / "pipe.json").exists() and not (d / "pipe.json").is_file()
