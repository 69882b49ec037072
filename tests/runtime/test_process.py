"""One loop-client API over two transports (a thread, a process of its own), and losing the client.

Real processes, real shared memory, real pipes. Nothing here asserts a timing: waits have
generous deadlines only so that a broken loop fails the test instead of hanging it.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import re
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from multiprocessing import resource_tracker, shared_memory

import numpy as np
import pytest

from exoffc_core.control.gains import FieldGains
from exoffc_core.errors import ExoffcError
from exoffc_core.model.kinematics import foot_position
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop import FakeClock
from exoffc_core.runtime.process import InThreadClient, LoopConfig, ProcessClient, _ring_on, build_loop, relay
from exoffc_core.runtime.telemetry import FLAG_FAULT, ROW_WIDTH, Telemetry, column

CONFIG = LoopConfig(history_seconds=5.0)
WAIT = 10.0
"""Deadline [s] for anything the loop should do within milliseconds (a hang guard, not a timing)."""


def wait_for(condition: Callable[[], object], what: str, timeout: float = WAIT) -> object:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if isinstance(value, np.ndarray) or value:
            return value
        time.sleep(0.005)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def assert_rows_consistent(rows: np.ndarray, config: LoopConfig) -> None:
    """Ticks strictly consecutive and every row one tick's snapshot (no torn or duplicated rows)."""
    assert rows.ndim == 2 and rows.shape[1] == ROW_WIDTH
    assert len(rows) > 0
    ticks = column(rows, "tick")
    assert np.all(ticks == np.round(ticks)), "tick numbers are integers"
    np.testing.assert_array_equal(np.diff(ticks), 1.0, err_msg="ticks are strictly consecutive")
    # The simulated leg's clock advances one period per tick (no pause or reset pose here), so
    # a row's time and tick come from the same tick only if t == tick · T.
    np.testing.assert_allclose(column(rows, "t"), ticks / config.rate_hz, rtol=0, atol=1e-9)
    params = config.patient.leg_params()
    q, foot = column(rows, "q"), column(rows, "foot")
    for i in range(len(rows)):
        fk = foot_position(params.thigh_length, params.shank_length, q[i])
        assert np.max(np.abs(fk - foot[i])) <= 1e-9, f"row {i} (tick {ticks[i]:.0f}): foot is not fk(q)"


def tau_is_zero(row: np.ndarray) -> bool:
    return bool(np.all(Telemetry(row).tau == 0.0))


def faulted(rows: np.ndarray) -> np.ndarray:
    """Per row: is FLAG_FAULT set, shape (k,)."""
    return (column(rows, "flags").astype(np.int64) & FLAG_FAULT) != 0


# -- the same client API on both transports -------------------------------------------------------


@pytest.fixture(params=["in-thread", "process"])
def client(request) -> Iterator[InThreadClient | ProcessClient]:
    c = InThreadClient(build_loop(CONFIG)) if request.param == "in-thread" else ProcessClient(CONFIG)
    try:
        yield c
    finally:
        c.close()


def test_submit_accepted_applies_at_its_tick(client) -> None:
    result = client.submit(C.SetAssistance(0.4))
    assert result.accepted, result.reason
    assert result.tick >= 0
    wait_for(lambda: (t := client.latest()) is not None and t.tick > result.tick + 1100, "ticks after the command")
    rows = client.history(2.0)
    ticks, level = column(rows, "tick"), column(rows, "assistance")
    after = ticks >= result.tick
    # Applied at a tick boundary: every row before the command's tick still has the default; from
    # that tick the level ramps down (1 s at least, ``ramp``) and then holds the new value.
    np.testing.assert_array_equal(level[~after], 1.0)
    ramp = level[after]
    assert ramp[0] < 1.0 and np.all(np.diff(ramp) <= 0.0)
    k = int(np.argmax(ramp == 0.4))
    assert ramp[k] == 0.4 and 995 <= k <= 1001, f"the ramp took {k} ticks"
    np.testing.assert_array_equal(ramp[k:], 0.4)


def test_submit_invalid_for_state_rejected_with_reason(client) -> None:
    result = client.submit(C.SetGains(FieldGains.paper()))
    assert not result.accepted
    assert result.tick == -1
    assert "continuous" in result.reason
    # The loop goes on with its own gains.
    t0 = wait_for(client.latest, "the first snapshot")
    wait_for(lambda: client.latest().tick > t0.tick, "another tick")
    assert client.latest().tunnel_half_width == CONFIG.gains.tunnel_half_width


def test_latest_tick_increases(client) -> None:
    first = wait_for(client.latest, "the first snapshot")
    assert isinstance(first, Telemetry)
    second = wait_for(lambda: (t := client.latest()).tick > first.tick and t, "a later snapshot")
    assert isinstance(second, Telemetry)
    assert second.t > first.t


def test_history_window_is_consecutive_and_consistent(client) -> None:
    wait_for(lambda: len(client.history(1.0)) >= 1000, "a full 1 s window")
    rows = client.history(1.0)
    assert 0 < len(rows) <= 1000
    assert_rows_consistent(rows, CONFIG)
    assert len(client.history(5.0)) <= round(CONFIG.history_seconds * CONFIG.rate_hz), (
        "never more than the ring's window"
    )


def test_inthread_close_is_idempotent_and_leaves_zero_torque() -> None:
    c = InThreadClient(build_loop(CONFIG))
    wait_for(lambda: (t := c.latest()) is not None and t.tick > 10, "ticks")
    c.close()
    assert not c.loop.running
    np.testing.assert_array_equal(c.loop.plant.read().tau_measured, 0.0)
    c.close()
    assert not c.loop.running


def test_process_close_is_idempotent_and_frees_shared_memory() -> None:
    c = ProcessClient(CONFIG)
    name = c.shm_name
    wait_for(lambda: (t := c.latest()) is not None and t.tick > 10, "ticks")
    c.close()
    assert not c.process.is_alive()
    assert c.process.exitcode == 0
    with pytest.raises(FileNotFoundError):
        shared_memory.SharedMemory(name=name)
    c.close()
    assert not c.process.is_alive()


def test_process_history_never_torn_at_speed_factor_10() -> None:
    config = LoopConfig(speed_factor=10.0, history_seconds=2.0)
    with ProcessClient(config) as c:
        wait_for(lambda: len(c.history(0.5)) == 500, "a full 0.5 s window")
        windows = [c.history(0.5) for _ in range(200)]
    newest = [column(w, "tick")[-1] for w in windows]
    assert newest[-1] > newest[0], "the loop ran on while the test read"
    for w in windows:
        assert len(w) == 500
        assert_rows_consistent(w, config)


# -- losing the client ----------------------------------------------------------------------------


def _lose_by_close(client_end) -> None:
    client_end.close()


def _lose_by_kill(client_end) -> None:
    # A real process holds the only other copy of the client's end; kill -9 closes it.
    holder = subprocess.Popen(
        [sys.executable, "-c", "import time; time.sleep(60)"], pass_fds=(client_end.fileno(),), close_fds=True
    )
    client_end.close()
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=WAIT)


@pytest.mark.parametrize("lose", [_lose_by_close, _lose_by_kill], ids=["pipe-closed", "kill-9-holder"])
def test_client_lost_on_fake_clock_zero_torque_within_3_ticks_and_latched(lose) -> None:
    loop = build_loop(CONFIG, clock=FakeClock())
    client_end, server_end = mp.Pipe()
    try:
        for _ in range(10):
            loop.step()
        before = loop.latest()
        assert not before.flag(FLAG_FAULT)
        assert np.any(before.tau != 0.0), "the controller was commanding torque before the loss"
        assert relay(loop, server_end, 0.0) == "ok", "no message yet, client still there"

        lose(client_end)
        assert relay(loop, server_end, 0.0) == "lost"

        for _n in range(1, 4):
            loop.step()
            t = loop.latest()
            if t.flag(FLAG_FAULT) and np.all(t.tau == 0.0):
                break
        else:
            raise AssertionError("no zero-torque fault snapshot within 3 ticks of losing the client")
        assert _n <= 3
        for _ in range(20):
            loop.step()
            t = loop.latest()
            assert t.flag(FLAG_FAULT), "the fault stays latched"
            np.testing.assert_array_equal(t.tau, 0.0)
        np.testing.assert_array_equal(loop.plant.read().tau_measured, 0.0)

        pending = loop.submit(C.ResetFault())
        loop.step()
        assert pending.result(0.0).accepted
        assert not loop.latest().flag(FLAG_FAULT)
        loop.step()
        assert np.all(loop.latest().tau == 0.0), "clearing the fault does not re-arm by itself"
        loop.submit(C.Arm())
        loop.step()
        loop.step()
        assert np.any(loop.latest().tau != 0.0), "control resumes after the operator clears the fault and arms"
    finally:
        server_end.close()
        loop.stop()


_KILLED_CLIENT = """
import time
from exoffc_core.runtime.process import LoopConfig, ProcessClient
client = ProcessClient(LoopConfig(orphan_grace=10.0))
print(client.shm_name, client.process.pid, flush=True)
time.sleep(120)
"""


def _read_line(stream, timeout: float) -> str:
    ready, _, _ = select.select([stream], [], [], timeout)
    if not ready:
        raise AssertionError(f"the client printed nothing within {timeout} s")
    return stream.readline()


def test_kill_9_of_the_client_process_zero_torque_and_fault(tmp_path) -> None:
    config = LoopConfig(orphan_grace=10.0)
    window = round(config.history_seconds * config.rate_hz)
    with open(tmp_path / "client.stderr", "w+") as stderr:
        client = subprocess.Popen(
            [sys.executable, "-c", _KILLED_CLIENT], stdout=subprocess.PIPE, stderr=stderr, text=True
        )
        loop_pid = None
        shm = ring = None
        try:
            line = _read_line(client.stdout, 60.0)
            stderr.seek(0)
            assert line, f"the client exited: {stderr.read()}"
            name, pid = line.split()
            loop_pid = int(pid)
            shm = shared_memory.SharedMemory(name=name)
            resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
            ring = _ring_on(shm, window)

            wait_for(lambda: ring.count > 50, "telemetry from the loop process")
            before = ring.history(50)
            assert not np.any(faulted(before))
            assert any(not tau_is_zero(r) for r in before), "the loop commanded torque while its client lived"

            killed_at = ring.count
            client.send_signal(signal.SIGKILL)
            client.wait(timeout=WAIT)

            def first_fault_row() -> np.ndarray | None:
                rows = ring.history(ring.count - killed_at + 1)
                hits = rows[faulted(rows)]
                return hits[0] if len(hits) else None

            fault_row = wait_for(first_fault_row, "a fault row after kill -9", timeout=2.0)
            assert tau_is_zero(fault_row)
            fault_tick = Telemetry(fault_row).tick
            wait_for(lambda: ring.latest().tick >= fault_tick + 200, "ticks after the fault")
            rows = ring.history(ring.count - killed_at + 1)
            later = rows[column(rows, "tick") >= fault_tick]
            assert len(later) > 200
            assert np.all(faulted(later)), "the fault stays latched"
            np.testing.assert_array_equal(column(later, "tau"), 0.0)
            os.kill(loop_pid, 0)  # the orphaned loop process is still up, at zero torque
        finally:
            if client.poll() is None:
                client.kill()
                client.wait()
            client.stdout.close()
            if loop_pid is not None:
                try:
                    os.kill(loop_pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            ring = None  # drop the views on the segment before closing it
            if shm is not None:
                shm.close()
                try:
                    # Registered again only so that unlink()'s own unregister finds it.
                    resource_tracker.register(shm._name, "shared_memory")  # type: ignore[attr-defined]
                    shm.unlink()
                except FileNotFoundError:
                    resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]


@pytest.mark.slow
def test_both_clients_give_per_cycle_metrics_from_the_telemetry():
    from exoffc_core.runtime.loop import FakeClock

    cfg = LoopConfig(history_seconds=10.0, speed_factor=10.0)
    with ProcessClient(cfg) as client:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and len(client.cycles()) < 1:
            time.sleep(0.1)
        cycles = client.cycles()
    assert len(cycles) >= 1 and 2.0 < cycles[0].duration < 4.0
    loop = build_loop(LoopConfig(history_seconds=10.0), clock=FakeClock())
    loop.run_for(7.0)
    in_thread = InThreadClient(loop, start=False).cycles()
    assert [round(c.duration, 3) for c in in_thread] == [round(c.duration, 3) for c in loop.completed_cycles][
        : len(in_thread)
    ]


@pytest.mark.parametrize(("sig", "says"), [(signal.SIGTERM, "it ended in order, exit code 0, torque zero"),
                                           (signal.SIGKILL, "it was killed by SIGKILL")])  # fmt: skip
def test_a_loop_process_that_went_away_is_said_to_have_ended_in_order_or_been_killed(sig, says) -> None:
    """SIGTERM (what a service manager sends the whole group) ends the loop in order, torque zero; SIGKILL kills it.
    The client says which, so a recording that ends with it does not read a stop as a crash, nor a crash as a stop."""
    c = ProcessClient(CONFIG)
    try:
        wait_for(lambda: (t := c.latest()) is not None and t.tick > 10, "ticks")
        os.kill(c.process.pid, sig)
        c.process.join(10.0)
        with pytest.raises(ExoffcError, match=re.escape(f"the loop process is gone: {says}")):
            c.query("status")
        result = c.submit(C.SetAssistance(0.5))
        assert not result.accepted and says in result.reason
    finally:
        c.close()
    assert c.gone() == "the loop process client is closed"
