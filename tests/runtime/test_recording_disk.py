"""A recording and a full disk: refused at the start without room, stopped safely when the disk fills (the free
space falling below the margin, ENOSPC on a write injected, and a real small tmpfs), the loop never stopped, no
file left damaged."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from blocking import returns_within

from exoffc_core.runtime import commands as C
from exoffc_core.runtime import recording
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.recording import Recorder
from exoffc_core.runtime.recording_file import ROW_BYTES, RecordingError, load_recording
from exoffc_core.runtime.telemetry import OFFSETS, ROW_WIDTH


def ticking_rows(rec: Recorder, until: threading.Event, n_max: int = 2_000_000) -> dict:
    """A stand-in loop thread: one row per call, tick numbered, until told or ``n_max``; what it saw."""
    out = {"sent": 0, "raised": None}

    def run() -> None:
        row = np.zeros(ROW_WIDTH)
        try:
            while not until.is_set() and out["sent"] < n_max:
                row[OFFSETS["tick"]] = out["sent"]
                rec.record(row)
                out["sent"] += 1
                if out["sent"] % 256 == 0:
                    time.sleep(0.0005)
        except BaseException as exc:  # the loop's thread must never see one
            out["raised"] = exc

    th = threading.Thread(target=run)
    th.start()
    out["thread"] = th
    return out


def wait_until_stopped(rec: Recorder, seconds: float = 30.0) -> None:
    end = time.monotonic() + seconds
    while rec.running and time.monotonic() < end:
        time.sleep(0.01)
    assert not rec.running, "the recorder did not stop itself"


def assert_whole(sidecar: Path, finished: bool = True) -> np.ndarray:
    """The recording loads, its rows file is whole rows, its ticks are 0, 1, 2 … with no gap; no stray file."""
    got = load_recording(sidecar)
    assert got.finished is finished
    size = sidecar.with_suffix(".rows").stat().st_size
    assert size % ROW_BYTES == 0 and size // ROW_BYTES == len(got.rows)
    ticks = got.column("tick")
    np.testing.assert_array_equal(ticks, np.arange(len(ticks)))
    assert sorted(p.name for p in sidecar.parent.iterdir()) == [f"{sidecar.stem}{s}" for s in
                                                               (".events.jsonl", ".json", ".rows")]  # fmt: skip
    return ticks


def test_a_recording_is_refused_at_the_start_without_room(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "_free_bytes", lambda folder: 100 * 2**20)
    with pytest.raises(RecordingError, match="only 100 MiB free .* below the 512 MiB a recording keeps free"):
        Recorder(tmp_path, "s", {}).start()
    assert list(tmp_path.iterdir()) == []


def test_the_free_space_falling_below_the_margin_stops_the_recording_not_the_rows(tmp_path, monkeypatch):
    free = [2**30]
    monkeypatch.setattr(recording, "_free_bytes", lambda folder: free[0])
    rec = Recorder(tmp_path, "s", {}, disk_check_interval=0.01).start()
    until = threading.Event()
    loop = ticking_rows(rec, until)
    rec.event(0.0, "note", "clinician", "before the disk filled")
    time.sleep(0.2)
    free[0] = 100 * 2**20  # another program fills the disk
    wait_until_stopped(rec)
    sent_when_stopped = loop["sent"]
    time.sleep(0.05)
    until.set()
    loop["thread"].join()
    assert loop["raised"] is None and loop["sent"] > sent_when_stopped  # the loop went on, unhindered
    assert rec.stop_reason.startswith("recording stopped: disk space low (100 MiB free, below the 512 MiB")
    returns_within(rec.stop)  # does not raise: the files are whole, the reason is on record
    ticks = assert_whole(rec.sidecar_path)
    meta = json.loads(rec.sidecar_path.read_text())
    assert meta["stop_reason"] == rec.stop_reason
    assert load_recording(rec.sidecar_path).events[0]["detail"] == "before the disk filled"
    assert len(ticks) > 0 and len(ticks) + meta["dropped_rows"] <= sent_when_stopped + 1


@pytest.mark.parametrize("partial", [0, 1000, ROW_BYTES * 3 + 17])
def test_enospc_on_a_write_keeps_whole_rows_and_stops_the_recording(tmp_path, monkeypatch, partial):
    """After 40 kB the disk is full: the write that fills it lands ``partial`` bytes (a row cut short), then ENOSPC;
    the rows file is cut back to whole rows, the final sidecar says why, every row is counted."""
    room = [40_000 + partial]
    real = recording._write

    def write(fd: int, data) -> int:
        if not os.readlink(f"/proc/self/fd/{fd}").endswith(".rows"):
            return real(fd, data)
        if room[0] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        k = real(fd, data[: room[0]])
        room[0] -= k
        return k

    monkeypatch.setattr(recording, "_write", write)
    rec = Recorder(tmp_path, "s", {}).start()
    until = threading.Event()
    loop = ticking_rows(rec, until, n_max=20_000)
    wait_until_stopped(rec)
    until.set()
    loop["thread"].join()
    assert loop["raised"] is None
    assert "No space left on device" in rec.stop_reason
    rec.stop()
    ticks = assert_whole(rec.sidecar_path)
    assert len(ticks) == (40_000 + partial) // ROW_BYTES
    # the batch that met the full disk is counted as dropped; rows sent once it stopped are not taken at all
    assert rec.dropped_rows > 0 and rec.rows_written + rec.dropped_rows <= loop["sent"]


def test_a_final_sidecar_the_full_disk_refuses_leaves_the_first_one_and_whole_rows(tmp_path, monkeypatch):
    rec = Recorder(tmp_path, "s", {}).start()
    for i in range(100):
        row = np.zeros(ROW_WIDTH)
        row[OFFSETS["tick"]] = i
        rec.record(row)
    rec.event(0.1, "note", "clinician", "kept in the event lines")
    time.sleep(0.1)  # written by now

    def full(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(recording, "_write", full)
    with pytest.raises(RecordingError, match="is incomplete: .*No space left on device"):
        rec.stop()
    ticks = assert_whole(rec.sidecar_path, finished=False)  # no temporary sidecar left behind
    assert len(ticks) == 100
    assert [e["detail"] for e in load_recording(rec.sidecar_path).events] == ["kept in the event lines"]


def test_the_loop_runs_on_when_its_recording_hits_a_full_disk_and_says_why(tmp_path, monkeypatch):
    loop = build_loop(LoopConfig(), clock=FakeClock())
    loop.run_for(0.1)
    loop.submit(C.StartRecording(str(tmp_path), "session"))
    loop.run_for(0.5)
    time.sleep(0.1)

    def full(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(recording, "_write", full)
    end = time.monotonic() + 20
    while loop.recorder.running and time.monotonic() < end:
        loop.run_for(0.05)
    ticks_then = loop.tick_count
    loop.run_for(1.0)
    status = loop.status()
    assert not loop.dead and loop.fault is None and loop.tick_count == ticks_then + 1000
    assert not status.recording and "No space left on device" in status.recording_note
    monkeypatch.setattr(recording, "_write", os.write)
    got = load_recording(tmp_path / "session.json")  # the final sidecar did not fit either: whole rows, cut short
    assert not got.finished and len(got.rows) >= 500
    np.testing.assert_array_equal(np.diff(got.column("tick")), 1.0)


TMPFS_SCRIPT = textwrap.dedent(
    """
    import json, os, subprocess, sys, threading, time
    from pathlib import Path
    import numpy as np
    folder = Path(sys.argv[1])
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=" + sys.argv[2], "tmpfs", str(folder)], check=True)
    from exoffc_core.runtime.recording import Recorder
    from exoffc_core.runtime.recording_file import ROW_BYTES, load_recording
    from exoffc_core.runtime.telemetry import OFFSETS, ROW_WIDTH
    rec = Recorder(folder, "s", {"rate_hz": 1000}, min_free_bytes=int(sys.argv[3]), disk_check_interval=0.01).start()
    sent, raised, row = 0, None, np.zeros(ROW_WIDTH)
    start = time.monotonic()
    try:
        while rec.running and time.monotonic() - start < 60:
            row[OFFSETS["tick"]] = sent
            rec.record(row)
            sent += 1
            if sent % 64 == 0:
                time.sleep(0.0002)
        for _ in range(1000):  # the loop goes on after the recording stopped
            rec.record(row)
    except BaseException as exc:
        raised = repr(exc)
    rec.stop()
    got = load_recording(folder / "s.json")
    print(json.dumps({
        "raised": raised, "reason": rec.stop_reason, "finished": got.finished, "rows": len(got.rows),
        "ticks_ok": bool(np.array_equal(got.column("tick"), np.arange(len(got.rows)))),
        "size": (folder / "s.rows").stat().st_size, "row_bytes": ROW_BYTES, "files": sorted(os.listdir(folder)),
        "free": os.statvfs(folder).f_bavail * os.statvfs(folder).f_frsize,
    }))
    """
)


def on_a_tiny_tmpfs(tmp_path: Path, size: str, min_free: int) -> dict:
    """The script in a private mount namespace (``unshare``: root, or a user namespace) on a tmpfs of ``size``."""
    (tmp_path / "disk").mkdir()
    unshare = shutil.which("unshare")
    if unshare is None or subprocess.run([unshare, "-rm", "true"], capture_output=True).returncode != 0:
        pytest.skip("this machine allows no private mount namespace (unshare -rm) for a real small filesystem")
    proc = subprocess.run([unshare, "-rm", sys.executable, "-c", TMPFS_SCRIPT, str(tmp_path / "disk"), size,
                           str(min_free)], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_real_small_filesystem_filling_up_stops_the_recording_with_whole_files(tmp_path):
    """2 MiB of tmpfs and no margin: the writes meet the real ENOSPC."""
    r = on_a_tiny_tmpfs(tmp_path, "2m", 0)
    assert r["raised"] is None and "No space left on device" in r["reason"] and r["finished"]  # in its reserve
    assert r["size"] % r["row_bytes"] == 0 and r["rows"] == r["size"] // r["row_bytes"] and r["ticks_ok"]
    assert r["rows"] * r["row_bytes"] > 1.5 * 2**20  # it filled the disk, as far as whole rows go
    assert r["files"] == ["s.events.jsonl", "s.json", "s.rows"]
    print(f"\n2 MiB tmpfs: {r['rows']} rows kept, finished sidecar: {r['finished']}, {r['free']} bytes left")


def test_a_real_small_filesystem_stops_the_recording_at_its_margin_before_it_is_full(tmp_path):
    """8 MiB of tmpfs with 4 MiB kept free: the writer's look at the free space stops it, the disk never fills."""
    r = on_a_tiny_tmpfs(tmp_path, "8m", 4 * 2**20)
    assert r["raised"] is None and r["reason"].startswith("recording stopped: disk space low")
    assert r["finished"] and r["ticks_ok"] and r["size"] == r["rows"] * r["row_bytes"]
    assert 3 * 2**20 < r["free"] <= 4 * 2**20 + 2**20
