"""PresetStore: safe names, symlinks, atomic writes under a crash, refusing bad files, history, revert, two writers."""

from __future__ import annotations

import datetime as dt
import json
import multiprocessing as mp
import os
import shutil
from pathlib import Path

import pytest

from exoffc_core.control.gains import FieldGains
from exoffc_core.presets import store as preset_store
from exoffc_core.presets.schema import (
    MAX_FILE_BYTES,
    Preset,
    PresetError,
    dump_preset,
    parse_preset,
)
from exoffc_core.presets.store import ALIASES, PresetStore

SHIPPED = Path(__file__).resolve().parents[2] / "presets"
WAIT = 300.0
"""Deadline [s] for the writer processes: only so that a deadlock fails instead of hanging (not a timing assert)."""


def preset(**change: object) -> Preset:
    return Preset(**{"patient_id": "p1", "display_name": "Patient one", **change})


@pytest.fixture
def store(tmp_path) -> PresetStore:
    return PresetStore(tmp_path / "store")


@pytest.fixture
def shipped_store(tmp_path) -> PresetStore:
    """A store holding a copy of the shipped presets."""
    d = tmp_path / "shipped"
    shutil.copytree(SHIPPED, d, ignore=shutil.ignore_patterns("*.md"))
    return PresetStore(d)


def listing(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


# -- names ------------------------------------------------------------------------------------

HOSTILE = ["../x", "/etc/passwd", "a/b", "..", ".", "", "x\x00y", "a" * 64, "A", "Default", "x.history",
           "x.previous", "café", "x.json", " x", "x ", "-x", "_x", "a\\b", "~", "x\n"]  # fmt: skip


@pytest.mark.parametrize("name", HOSTILE)
def test_hostile_names_are_refused_everywhere(tmp_path, store, name):
    """path_of, load, save, delete, history, revert and duplicate refuse the name; nothing is written anywhere."""
    store.save("ok", preset())
    before_store, before_root = listing(store.directory), listing(tmp_path)
    calls = [
        lambda: store.path_of(name), lambda: store.load(name), lambda: store.save(name, preset()),
        lambda: store.save(name, preset(), must_exist=False), lambda: store.delete(name),
        lambda: store.history(name), lambda: store.revert(name), lambda: store.duplicate("ok", name),
        lambda: store.duplicate(name, "ok2"),
    ]  # fmt: skip
    for call in calls:
        with pytest.raises(PresetError):
            call()
    assert listing(store.directory) == before_store
    assert listing(tmp_path) == before_root
    assert not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("name", [None, 3, b"default", ["default"]])
def test_non_string_names_are_refused(store, name):
    """A name is a string."""
    with pytest.raises(PresetError, match="string"):
        store.path_of(name)


@pytest.mark.parametrize("name", ["a", "0", "a" * 63, "x-y_z", "patient-007", "paper-fig6"])
def test_plain_names_are_allowed(store, name):
    """Lower-case letters, digits, '-' and '_' up to 63 characters are plain files of the store."""
    assert store.path_of(name) == store.directory / f"{name}.json"
    store.save(name, preset())
    assert store.load(name).patient_id == "p1"
    assert name in store.names()


def test_symlink_out_of_the_store_is_refused(tmp_path, store):
    """A symlink inside the store to a file outside: load, save, delete and revert refuse it; the outside file is
    untouched."""
    outside = tmp_path / "outside.json"
    outside.write_text(dump_preset(preset(display_name="Outside")))
    before = outside.read_bytes()
    (store.directory / "evil.json").symlink_to(outside)
    with pytest.raises(PresetError, match="outside"):
        store.load("evil")
    for call in (lambda: store.save("evil", preset()), lambda: store.save("evil", preset(), must_exist=True),
                 lambda: store.delete("evil"), lambda: store.revert("evil"),
                 lambda: store.duplicate("evil", "copy")):  # fmt: skip
        with pytest.raises(PresetError):
            call()
    assert outside.read_bytes() == before
    assert (store.directory / "evil.json").is_symlink()
    assert listing(tmp_path) == ["outside.json", "store"]
    assert not list(store.directory.glob("*.tmp")) and not list(store.directory.glob(".*.tmp"))


def test_dangling_symlink_out_is_not_followed_by_save(tmp_path, store):
    """A symlink to a missing file outside: save refuses and does not create that file."""
    target = tmp_path / "elsewhere" / "new.json"
    target.parent.mkdir()
    (store.directory / "ghost.json").symlink_to(target)
    with pytest.raises(PresetError):
        store.save("ghost", preset())
    assert not target.exists()


def test_symlinked_store_directory_works(tmp_path):
    """A store opened through a symlinked directory still accepts its own names."""
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to(real, target_is_directory=True)
    store = PresetStore(tmp_path / "link")
    store.save("a", preset())
    assert (real / "a.json").is_file()
    assert store.load("a").display_name == "Patient one"


def test_symlink_within_the_store_is_allowed(store):
    """A symlink to another preset of the same directory is an alias, not an escape."""
    store.save("a", preset(display_name="A"))
    (store.directory / "b.json").symlink_to("a.json")
    assert store.load("b").display_name == "A"


def test_symlinked_previous_file_out_is_refused_before_writing(tmp_path, store):
    """If the previous-version file is a symlink out, save refuses before touching the preset."""
    store.save("a", preset(display_name="A"))
    outside = tmp_path / "outside-previous.json"
    (store.directory / "a.previous.json").symlink_to(outside)
    before = store.path_of("a").read_bytes()
    with pytest.raises(PresetError):
        store.save("a", preset(display_name="B"))
    assert store.path_of("a").read_bytes() == before
    assert not outside.exists()


def test_symlinked_history_out_refuses_the_save_before_writing(tmp_path, store):
    """If the history file is a symlink out, save refuses and the preset stays as it was."""
    store.save("a", preset(display_name="A"))
    store.path_of("a", ".history.jsonl").unlink()
    outside = tmp_path / "outside-log.jsonl"
    (store.directory / "a.history.jsonl").symlink_to(outside)
    with pytest.raises(PresetError):
        store.save("a", preset(display_name="B"))
    assert not outside.exists()
    assert store.load("a").display_name == "A"


def test_symlinked_lock_file_out_creates_nothing_outside(tmp_path, store):
    """A planted .<name>.lock symlink does not make the store create files outside its directory."""
    outside = tmp_path / "planted"
    (store.directory / ".a.lock").symlink_to(outside)
    try:
        store.save("a", preset())
    except PresetError:
        pass
    assert not outside.exists()


def test_names_ignores_files_that_are_not_presets(store):
    """names() lists the presets only: not history, previous, lock, temp, other or badly named files."""
    store.save("b", preset())
    store.save("b", preset(notes="again"))
    store.save("a", preset())
    d = store.directory
    for junk in ("notes.txt", "Upper.json", "bad name.json", ".hidden.json", "x.previous.json", "x.history.json",
                 ".b.json.abc123.tmp", "c.json.bak", "README.md"):  # fmt: skip
        (d / junk).write_text("{}")
    assert (d / "b.previous.json").exists() and (d / "b.history.jsonl").exists() and (d / ".b.lock").exists()
    assert store.names() == ["a", "b"]


def test_names_of_an_empty_store(tmp_path):
    """A new directory is created and is empty."""
    store = PresetStore(tmp_path / "new" / "dir")
    assert store.directory.is_dir()
    assert store.names() == []


def test_names_lists_only_what_load_can_open(tmp_path, store):
    """Every listed name loads: a directory named x.json and a symlink out are not presets."""
    store.save("a", preset())
    (store.directory / "dir.json").mkdir()
    outside = tmp_path / "outside.json"
    outside.write_text(dump_preset(preset()))
    (store.directory / "evil.json").symlink_to(outside)
    assert store.names() == ["a"]


def test_load_of_a_directory_is_a_preset_error(store):
    """A directory where a preset file should be gives a PresetError, not an OSError."""
    (store.directory / "dir.json").mkdir()
    with pytest.raises(PresetError):
        store.load("dir")


# -- loading and saving -----------------------------------------------------------------------


def test_load_of_a_missing_preset(store):
    """A missing preset is a PresetError naming it."""
    with pytest.raises(PresetError, match="no preset 'nobody'"):
        store.load("nobody")


def test_save_then_load_round_trip(store):
    """What save returns is what load gives back; modified is set now, created kept on the first save."""
    p = preset(assistance=0.4, notes="héllo ✓", created=dt.datetime(2025, 5, 6, 7, 8, 9, tzinfo=dt.UTC))
    before = dt.datetime.now(dt.UTC).replace(microsecond=0)
    written = store.save("rt", p)
    assert store.load("rt") == written
    assert written.created == p.created
    assert written.modified >= before
    assert written.model_copy(update={"modified": p.modified}) == p
    assert parse_preset(store.path_of("rt").read_bytes()) == written


def test_a_preset_saved_as_a_new_one_is_created_when_it_is_written(store, monkeypatch):
    """created_now: created is the write time, the same clock reading as modified (on a clock whose every
    reading is a second later than the one before, two readings would differ)."""
    real = dt.datetime
    seconds = iter(range(10**6))

    class Clock(dt.datetime):
        @classmethod
        def now(cls, tz=None):
            return real(2026, 1, 2, 3, 4, 5, tzinfo=dt.UTC) + dt.timedelta(seconds=next(seconds))

    old = preset(created=real(2020, 1, 1, tzinfo=dt.UTC))
    monkeypatch.setattr(dt, "datetime", Clock)
    written = store.save("fresh", old, must_exist=False, created_now=True)
    copy = store.save("copy", old, must_exist=False)
    monkeypatch.undo()
    assert written.created == written.modified and written.created > old.created
    assert store.load("fresh").created == store.load("fresh").modified
    assert copy.created == old.created, "a copy keeps its own"


def test_save_keeps_created_of_the_existing_file(store):
    """Saving over a preset keeps the file's created time, whatever the new object carries."""
    first = store.save("k", preset())
    second = store.save("k", preset(created=dt.datetime(2000, 1, 1, tzinfo=dt.UTC), notes="n"))
    assert second.created == first.created
    assert store.load("k").created == first.created


def test_save_must_exist(store):
    """must_exist=True refuses creating; False refuses overwriting; None does either."""
    with pytest.raises(PresetError, match="no preset 'm'"):
        store.save("m", preset(), must_exist=True)
    assert not store.path_of("m").exists() and store.history("m") == []
    store.save("m", preset(notes="one"), must_exist=False)
    before = store.path_of("m").read_bytes()
    with pytest.raises(PresetError, match="exists already"):
        store.save("m", preset(notes="two"), must_exist=False)
    assert store.path_of("m").read_bytes() == before
    assert len(store.history("m")) == 1
    store.save("m", preset(notes="three"), must_exist=True)
    assert store.load("m").notes == "three"
    store.save("m", preset(notes="four"))
    store.save("n", preset(notes="five"))
    assert (store.load("m").notes, store.load("n").notes) == ("four", "five")


def test_the_alias_paper_is_paper_fig6(shipped_store):
    """load("paper") is the paper-fig6 preset; saving as "paper" writes paper-fig6."""
    assert ALIASES["paper"] == "paper-fig6"
    assert shipped_store.path_of("paper") == shipped_store.path_of("paper-fig6")
    p = shipped_store.load("paper")
    assert p == shipped_store.load("paper-fig6")
    assert p.gains == FieldGains.named("paper")
    shipped_store.save("paper", p.model_copy(update={"notes": "edited via the alias"}), must_exist=True)
    assert shipped_store.load("paper-fig6").notes == "edited via the alias"
    assert shipped_store.history("paper") == shipped_store.history("paper-fig6") != []
    assert "paper" not in shipped_store.names()


def test_the_shipped_presets_load_from_a_copy(shipped_store):
    """Every shipped preset loads through the store."""
    names = shipped_store.names()
    assert {"default", "paper-fig5", "paper-fig6"} <= set(names)
    for name in names:
        assert shipped_store.load(name).schema_version == 2


# -- crash between writing and renaming -------------------------------------------------------


def _crash_on(file_name: str):
    def hook(tmp: str, path: Path) -> None:
        assert Path(tmp).is_file() and Path(tmp).parent == path.parent
        if path.name == file_name:
            raise RuntimeError("power cut")

    return hook


@pytest.mark.parametrize("crash_on", ["c.json", "c.previous.json"])
def test_crash_before_rename_leaves_the_old_file_intact(store, monkeypatch, crash_on):
    """A crash between writing the temp file and the rename: the old file is byte-identical, loads, no temp remains."""
    store.save("c", preset(display_name="Old"))
    store.save("c", preset(display_name="Old", notes="second"))
    before = store.path_of("c").read_bytes()
    history_before = store.history("c")
    monkeypatch.setattr(preset_store, "_before_rename", _crash_on(crash_on))
    with pytest.raises(RuntimeError, match="power cut"):
        store.save("c", preset(display_name="New"))
    assert store.path_of("c").read_bytes() == before
    assert store.load("c").notes == "second"
    assert [n for n in listing(store.directory) if n.endswith(".tmp")] == []
    assert store.history("c") == history_before
    assert parse_preset(store.path_of("c", ".previous.json").read_bytes()).display_name == "Old"
    monkeypatch.undo()
    store.save("c", preset(display_name="New"))
    assert store.load("c").display_name == "New"


def test_crash_on_the_first_save_leaves_nothing(store, monkeypatch):
    """A crash while creating a preset leaves no preset, no temp file and no history."""
    monkeypatch.setattr(preset_store, "_before_rename", _crash_on("f.json"))
    with pytest.raises(RuntimeError):
        store.save("f", preset())
    assert "f" not in store.names()
    assert [n for n in listing(store.directory) if n.endswith(".tmp") or n.startswith("f.")] == []
    with pytest.raises(PresetError):
        store.load("f")


# -- bad files already on disk ----------------------------------------------------------------


BAD_FILES = {
    "malformed": '{"schema_version": 2, "patient_id": ',
    "unknown version": json.dumps({"schema_version": 3, "patient_id": "x", "display_name": "X"}),
    "invalid field": json.dumps({**json.loads(dump_preset(preset())), "assistance": 7}),
    "not an object": "[]",
    "too large": " " * (MAX_FILE_BYTES + 10),
}


@pytest.mark.parametrize("kind", BAD_FILES)
def test_bad_existing_file_is_refused_and_not_overwritten(store, kind):
    """load raises; save over it raises too (it reads the old file first) and changes nothing on disk."""
    path = store.path_of("bad")
    path.write_text(BAD_FILES[kind])
    before = path.read_bytes()
    with pytest.raises(PresetError, match="preset 'bad'|not known"):
        store.load("bad")
    for must_exist in (None, True):
        with pytest.raises(PresetError):
            store.save("bad", preset(), must_exist=must_exist)
    assert path.read_bytes() == before
    assert listing(store.directory) == [".bad.lock", "bad.json"]
    assert store.history("bad") == []


def test_too_large_file_says_so(store):
    """A file over the limit is refused as larger than allowed (it is not read whole)."""
    store.path_of("big").write_bytes(b" " * (MAX_FILE_BYTES * 4))
    with pytest.raises(PresetError, match="larger than"):
        store.load("big")


def test_a_bad_file_can_still_be_deleted(store):
    """Delete does not need to parse: a malformed preset can be removed, then saved anew."""
    store.path_of("bad").write_text("{")
    store.delete("bad")
    assert not store.path_of("bad").exists()
    store.save("bad", preset())
    assert store.load("bad").patient_id == "p1"


# -- history and revert -----------------------------------------------------------------------


def test_history_logs_field_old_new_when_who(store):
    """Each save appends (field, old, new) for every changed leaf, when and who; the first says created."""
    t0 = dt.datetime.now(dt.UTC).replace(microsecond=0)
    base = preset()
    store.save("h", base, who="therapist-1")
    store.save("h", base.model_copy(update={"assistance": 0.5}), who="therapist-2")
    store.save("h", base.model_copy(update={"assistance": 0.5, "gains": base.gains.replace(tangential_push=70.0)}),
               who="therapist-1")  # fmt: skip
    store.save("h", base.model_copy(update={"assistance": 0.5, "gains": base.gains.replace(tangential_push=70.0),
                                            "display_name": "Renamed"}))  # fmt: skip
    log = store.history("h")
    assert len(log) == 4
    assert log[0]["changes"] == [{"field": "(created)", "old": None, "new": "h"}]
    assert [e["changes"] for e in log[1:]] == [
        [{"field": "assistance", "old": 1.0, "new": 0.5}],
        [{"field": "gains.tangential_push", "old": 50.0, "new": 70.0}],
        [{"field": "display_name", "old": "Patient one", "new": "Renamed"}],
    ]
    assert [e["who"] for e in log] == ["therapist-1", "therapist-2", "therapist-1", "local"]
    for e in log:
        when = dt.datetime.fromisoformat(e["when"])
        assert when.tzinfo is not None and when >= t0
    lines = store.path_of("h", ".history.jsonl").read_text().splitlines()
    assert [json.loads(line) for line in lines] == log


def test_history_of_an_unsaved_preset_is_empty(store):
    """Never saved here: no history."""
    assert store.history("never") == []


def test_revert_goes_back_one_step_and_is_logged(store):
    """revert restores the version before the last save and logs it as a revert (one step, not a stack)."""
    store.save("r", preset(assistance=0.9))
    store.save("r", preset(assistance=0.6))
    store.save("r", preset(assistance=0.3))
    back = store.revert("r", who="nurse")
    assert back.assistance == 0.6 and store.load("r").assistance == 0.6
    last = store.history("r")[-1]
    assert last["who"] == "nurse (revert)"
    assert last["changes"] == [{"field": "assistance", "old": 0.3, "new": 0.6}]
    assert len(store.history("r")) == 4
    assert back.created == store.load("r").created
    # One step only: the version the revert replaced is now the previous one, so a second revert undoes it.
    assert store.revert("r").assistance == 0.3


def test_revert_without_a_previous_version(store):
    """A preset saved once, or not at all, has nothing to revert to; the file is unchanged."""
    with pytest.raises(PresetError, match="no earlier"):
        store.revert("r")
    store.save("r", preset())
    before = store.path_of("r").read_bytes()
    with pytest.raises(PresetError, match="no earlier"):
        store.revert("r")
    assert store.path_of("r").read_bytes() == before
    assert len(store.history("r")) == 1


def test_duplicate(store):
    """duplicate copies a preset under a new name with a history of its own; it never overwrites."""
    store.save("src", preset(notes="original"))
    store.save("dst-taken", preset(notes="taken"))
    copy = store.duplicate("src", "dst", who="me")
    assert store.load("dst") == copy
    assert copy.notes == "original" and copy.created == store.load("src").created
    assert store.history("dst") == [{"when": store.history("dst")[0]["when"], "who": "me",
                                     "changes": [{"field": "(created)", "old": None, "new": "dst"}]}]  # fmt: skip
    with pytest.raises(PresetError, match="exists already"):
        store.duplicate("src", "dst-taken")
    assert store.load("dst-taken").notes == "taken"
    with pytest.raises(PresetError, match="no preset"):
        store.duplicate("missing", "new")
    assert "new" not in store.names()


def test_delete_removes_the_preset_its_previous_and_history(store):
    """delete removes <name>.json, .previous.json and .history.jsonl, and only those."""
    store.save("d", preset())
    store.save("d", preset(notes="2"))
    store.save("keep", preset())
    for suffix in (".json", ".previous.json", ".history.jsonl"):
        assert store.path_of("d", suffix).exists()
    store.delete("d")
    for suffix in (".json", ".previous.json", ".history.jsonl"):
        assert not store.path_of("d", suffix).exists()
    assert store.names() == ["keep"]
    assert store.history("d") == []
    with pytest.raises(PresetError, match="no preset 'd' to delete"):
        store.delete("d")
    with pytest.raises(PresetError):
        store.revert("d")
    assert store.load("keep").patient_id == "p1"


# -- two clients at once ----------------------------------------------------------------------

ROUNDS = 20


def _client(directory: str, field: str, label: str, barrier) -> None:
    """One client process: load, change its own field, save, ROUNDS times."""
    store = PresetStore(directory)
    who = f"{label}:{os.getpid()}"
    barrier.wait(WAIT)
    for i in range(ROUNDS):
        p = store.load("shared")
        store.save("shared", p.model_copy(update={field: _value(i)}), who=who, must_exist=True)


def _value(i: int) -> float:
    return round(0.01 * (i + 1), 2)


def test_two_clients_saving_at_once(store):
    """Two processes saving one preset: one valid file, every save in the history, in a consistent order."""
    store.save("shared", preset(), who="setup")
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(2)
    procs = [ctx.Process(target=_client, args=(str(store.directory), field, label, barrier))
             for field, label in (("assistance", "A"), ("compensation", "B"))]  # fmt: skip
    for p in procs:
        p.start()
    for p in procs:
        p.join(WAIT)
    for p in procs:
        if p.is_alive():
            p.kill()
    assert [p.exitcode for p in procs] == [0, 0]

    final = store.load("shared")
    parse_preset(store.path_of("shared", ".previous.json").read_bytes())
    assert [n for n in listing(store.directory) if n.endswith(".tmp")] == []
    lines = store.path_of("shared", ".history.jsonl").read_text().splitlines()
    log = [json.loads(line) for line in lines]
    assert len(log) == 1 + 2 * ROUNDS
    assert log[0]["who"] == "setup" and log[0]["changes"][0]["field"] == "(created)"

    whos = {e["who"] for e in log[1:]}
    assert len(whos) == 2 and {w.split(":")[0] for w in whos} == {"A", "B"}
    expected = {"A": "assistance", "B": "compensation"}
    current = {"assistance": 1.0, "compensation": 1.0}
    for e in log[1:]:
        own = expected[e["who"].split(":")[0]]
        for c in e["changes"]:
            assert c["field"] in current
            assert c["old"] == current[c["field"]]  # each save saw the file the one before it wrote
            current[c["field"]] = c["new"]
        assert any(c["field"] == own for c in e["changes"])
    for label, field in expected.items():
        mine = [
            c["new"] for e in log[1:] if e["who"].startswith(label + ":") for c in e["changes"] if c["field"] == field
        ]
        assert mine == [_value(i) for i in range(ROUNDS)]
    assert (final.assistance, final.compensation) == (current["assistance"], current["compensation"])
