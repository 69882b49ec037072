"""Recording a loop from outside its process: the ring read by count, the event journal, and a real loop process
recorded through its shared memory with every tick and every event, and ended whole when the process dies."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from exoffc_core.runtime import commands as C
from exoffc_core.runtime.event_journal import EventJournal, event_record
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.loop_recording import LoopRecording
from exoffc_core.runtime.process import InThreadClient, LoopConfig, ProcessClient, build_loop
from exoffc_core.runtime.recording_file import load_recording
from exoffc_core.runtime.telemetry import OFFSETS, ROW_WIDTH, TelemetryRing, column

WAIT = 30.0
"""A hang guard [s], not a timing."""


def wait_for(condition, what: str, timeout: float = WAIT):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def numbered(i: int) -> np.ndarray:
    row = np.full(ROW_WIDTH, float(i))
    row[OFFSETS["tick"]] = i
    return row


def test_rows_since_gives_the_rows_from_a_count_and_says_when_some_were_overwritten():
    ring = TelemetryRing(100)
    for i in range(50):
        ring.write(numbered(i))
    first, rows = ring.rows_since(10)
    assert first == 10 and np.array_equal(rows[:, OFFSETS["tick"]].ravel(), np.arange(10, 50))
    assert ring.rows_since(50)[1].shape == (0, ROW_WIDTH) and ring.rows_since(2**62)[0] == 50
    for i in range(50, 1000):
        ring.write(numbered(i))
    first, rows = ring.rows_since(10)  # the window is the last 100: 890 rows were lost to this reader
    assert first == 900 and np.array_equal(rows[:, OFFSETS["tick"]].ravel(), np.arange(900, 1000))


def test_rows_since_a_running_writer_never_tears_or_skips_a_row():
    ring = TelemetryRing(500)
    done = threading.Event()

    def writer() -> None:
        for i in range(300_000):
            ring.write(numbered(i))
        done.set()

    th = threading.Thread(target=writer)
    th.start()
    got, nxt = [], 0
    while not done.is_set() or nxt < ring.count:
        first, rows = ring.rows_since(nxt)
        assert first >= nxt
        if len(rows):
            assert np.all(rows == rows[:, OFFSETS["tick"]])  # each row whole: one tick's values throughout
            np.testing.assert_array_equal(np.diff(rows[:, OFFSETS["tick"]].ravel()), 1.0)
            assert rows[0, OFFSETS["tick"]][0] == first
            got.append((first, len(rows)))
        nxt = first + len(rows)
    th.join()
    assert nxt == 300_000 and sum(k for _, k in got) <= 300_000


def test_the_journal_numbers_its_events_keeps_the_last_and_says_what_it_forgot():
    journal = EventJournal(capacity=10)
    for i in range(15):
        journal.append(event_record(i * 0.1, "k", "test", {"i": i, "a": np.arange(2), "t": (1, 2)}))
    page = journal.since(3)
    assert page.first == 3 and page.next == 15 and page.events[0]["detail"] == {"i": 3, "a": [0, 1], "t": [1, 2]}
    for i in range(15, 40):
        journal.append(event_record(i, "k", "test", ""))
    page = journal.since(3)
    assert page.first >= 40 - 20 and page.next == 40 and [e["t"] for e in page.events][-1] == 39.0
    assert journal.since(40).events == () and journal.since(10**9).first == 40


def test_a_loop_driven_here_is_recorded_tick_for_tick_by_a_reader_thread(tmp_path):
    """The loop on this thread, as fast as it goes; the recording's thread reads its ring meanwhile."""
    loop = build_loop(LoopConfig(history_seconds=2.0), clock=FakeClock())
    client = InThreadClient(loop, start=False)
    loop.run_for(0.3)
    rec = LoopRecording(client, tmp_path, "session", {"preset_id": "P-007"}, poll_interval=0.005).start()
    start_tick = loop.tick_count
    loop.submit(C.SetAssistance(0.7, sender="clinician"))
    for _ in range(10):
        loop.run_for(0.5)
        time.sleep(0.002)
    end_tick = loop.tick_count
    expected = loop.history(1.0)
    rec.stop()
    got = load_recording(tmp_path / "session.json")
    ticks = got.column("tick")
    np.testing.assert_array_equal(ticks, np.arange(start_tick, end_tick))
    assert got.meta["dropped_rows"] == 0 and got.finished and got.settings["preset_id"] == "P-007"
    np.testing.assert_array_equal(got.rows[-len(expected) :], expected)  # bit-exact
    assert [(e["kind"], e["sender"]) for e in got.events] == [("SetAssistance", "clinician")]
    assert got.settings["rate_hz"] == 1000.0 and "gains" in got.settings


@pytest.mark.slow
def test_a_loop_in_its_own_process_is_recorded_through_shared_memory_with_every_tick(tmp_path):
    with ProcessClient(LoopConfig(history_seconds=10.0)) as client:
        wait_for(lambda: client.latest() is not None, "the first tick")
        rec = LoopRecording(client, tmp_path, "session", {"preset_id": "P-1"}).start()
        assert client.submit(C.SetAssistance(0.5, sender="clinician-A")).accepted
        assert client.submit(C.SetTunnelWidth(0.03, sender="clinician-A")).accepted
        time.sleep(1.5)
        rec.stop()
        history = client.history()
    got = load_recording(tmp_path)
    ticks = got.column("tick")
    np.testing.assert_array_equal(np.diff(ticks), 1.0)
    assert len(ticks) > 1000 and got.meta["dropped_rows"] == 0 and rec.dropped_events == 0
    common = np.isin(column(history, "tick"), ticks)
    np.testing.assert_array_equal(got.rows[np.isin(ticks, column(history, "tick"))], history[common])
    kinds = [(e["kind"], e["sender"], e["detail"]["accepted"]) for e in got.events]
    assert kinds == [("SetAssistance", "clinician-A", True), ("SetTunnelWidth", "clinician-A", True)]
    level = got.column("assistance")
    assert level[0] == 1.0 and level[-1] == 0.5  # the level over time, ramped, in the rows


@pytest.mark.slow
def test_a_recording_whose_loop_process_dies_ends_whole_and_says_why(tmp_path):
    client = ProcessClient(LoopConfig(history_seconds=10.0))
    try:
        wait_for(lambda: client.latest() is not None, "the first tick")
        rec = LoopRecording(client, tmp_path, "session").start()
        time.sleep(0.5)
        os.kill(client.process.pid, signal.SIGKILL)
        wait_for(lambda: not rec.running, "the recording to stop itself")
        assert "the loop cannot be read" in rec.stop_reason
        rec.stop()
    finally:
        client.close()
    got = load_recording(tmp_path)
    assert got.finished and got.meta["stop_reason"] == rec.stop_reason and len(got.rows) > 300
    np.testing.assert_array_equal(np.diff(got.column("tick")), 1.0)
