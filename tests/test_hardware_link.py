"""The host UDP link (``HardwareLink``) against the device emulator, over real sockets on 127.0.0.1.

No sleep is an assertion: every wait polls a condition with a deadline.
"""

from __future__ import annotations

import gc
import math
import multiprocessing as mp
import statistics
import time

import numpy as np
import pytest
from pydantic import ValidationError

from exoffc_core import hardware_protocol as hp
from exoffc_core.controller import AdaptiveFFC
from exoffc_core.emulator import Emulator, FaultInjection, run_emulator
from exoffc_core.gains import FieldGains
from exoffc_core.hardware_link import HardwareLink, LinkError, LinkState
from exoffc_core.loop_process import LoopConfig
from exoffc_core.plant import PlantState, SimulatedLeg, check_plant
from exoffc_core.velocity import VelocityEstimator

Q0 = (math.radians(170.0), math.radians(25.0))
REJECTIONS = ("size", "magic", "version", "crc", "value")


@pytest.fixture
def emu():
    e = Emulator(port=0)
    yield e
    e.close()


def link_to(e: Emulator, **kw) -> HardwareLink:
    return HardwareLink("127.0.0.1", e.port, **kw)


def until(cond, timeout: float = 2.0, step=None) -> bool:
    """Poll ``cond`` (calling ``step`` between polls) until it holds or ``timeout`` passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        if step is not None:
            step()
    return cond()


def drive(link: HardwareLink, ticks: int, tau=(0.0, 0.0)) -> None:
    for _ in range(ticks):
        link.apply(np.asarray(tau, dtype=float))
        link.read()


def test_check_plant_passes_against_the_emulator(emu):
    # timeout: each apply waits for its own reply, so a slow first tick (a thread switch) cannot
    # make check_plant see the same timestamp twice. With the default (one period) wait a late
    # reply is taken at the next tick instead, which is the real-time behaviour.
    link = link_to(emu, timeout=0.05)
    assert not link.is_simulated
    state = link.read()
    assert isinstance(state, PlantState) and isinstance(state, LinkState)
    with pytest.raises(LinkError):
        link.reset(np.zeros(2))
    check_plant(link)
    assert link.closed
    with pytest.raises(RuntimeError):
        link.apply(np.zeros(2))
    with pytest.raises(RuntimeError):
        link.heartbeat()
    # close sent a zero-torque, enable-low command: the emulator took it and is not applying torque
    assert until(lambda: emu.counters["command"] >= 52)
    assert not emu.enabled


def direct_leg() -> SimulatedLeg:
    config = LoopConfig(q0=Q0)
    path = config.build_path()
    return SimulatedLeg(path, config.patient, 1000.0, np.asarray(Q0), default_cycle_time=path.length / config.gains.free_speed)


def closed_loop(plant, ticks: int, before_first=None):
    ctrl = AdaptiveFFC(plant_path(), gains=FieldGains())
    vel = VelocityEstimator(1e-3)
    qs, ds = [], []
    for k in range(ticks):
        st = plant.read()
        tau = ctrl.step(st.q, vel.update(st.q), 1e-3)
        if k == 0 and before_first is not None:
            before_first()  # after the first (slow: gain checks) control step, before the first command
        plant.apply(tau)
        qs.append(np.array(st.q))
        ds.append(ctrl.last.projection.d if ctrl.last is not None else math.nan)
    qs.append(np.array(plant.read().q))
    return np.array(qs), np.array(ds)


_PATH = None


def plant_path():
    global _PATH
    if _PATH is None:
        _PATH = LoopConfig(q0=Q0).build_path()
    return _PATH


def test_closed_loop_over_the_link_matches_the_simulated_leg_exactly(emu, record_property):
    ticks = 2000
    link = link_to(emu, timeout=0.05)
    t0 = time.monotonic()
    # A heartbeat (enable low) right before the first command: it clears a device-watchdog latch
    # if building the controller or its first step took longer than 20 ms, and does not advance the leg.
    trips = []

    def first() -> None:
        link.heartbeat()
        trips.append(emu.counters["watchdog"])

    gc.collect()
    gc.disable()  # a collection of pytest's heap can pause the host for more than the device's 20 ms
    try:
        q_link, d_link = closed_loop(link, ticks, before_first=first)
    finally:
        gc.enable()
    elapsed = time.monotonic() - t0
    trips.append(emu.counters["watchdog"])
    quality = link.quality()
    counters = dict(link.counters)
    link.close()
    q_direct, d_direct = closed_loop(direct_leg(), ticks)
    assert trips[1] == trips[0], "the host paused > 20 ms mid-run: the device latched"
    assert counters.get("reply_timeout", 0) == 0 and counters["accepted"] == ticks + 2, counters
    assert np.max(np.abs(q_link - q_direct)) < 1e-9
    assert np.max(np.abs(d_link[1000:])) < 0.02  # the foot follows: |d| < 2 cm after 1 s
    assert np.max(np.abs(d_link[1000:])) < np.max(np.abs(d_link[:50])) + 1e-3
    record_property("ticks_per_s", round(ticks / elapsed))
    record_property("latency_mean_ms", round(quality.latency_ms, 3))
    record_property("latency_p99_ms", round(quality.latency_p99_ms, 3))
    print(f"\nclosed loop: {ticks} ticks in {elapsed:.2f} s ({ticks / elapsed:.0f}/s); {quality}")
    assert quality.loss_pct == 0.0 and quality.rate_hz > 0


def test_drop_is_counted_as_loss(emu):
    link = link_to(emu, timeout=0.003)
    emu.set_faults(drop_pct=20.0, seed=1)
    drive(link, 400)
    q = link.quality()
    assert 5.0 < q.loss_pct < 40.0
    assert link.counters["seq_gap"] > 0 and link.counters["reply_timeout"] > 0
    assert link.counters["seq_gap"] == emu.counters["dropped"]


def test_delay_raises_latency(emu):
    link = link_to(emu, timeout=0.05)
    drive(link, 200)
    base = link.quality().latency_ms
    emu.set_faults(delay_s=0.005)
    link.reply_timeout = 0.001
    drive(link, 300)
    assert until(lambda: link.quality().latency_ms > 4.0, 1.0, step=lambda: drive(link, 1))
    late = link.quality()
    print(f"\nlatency no delay {base:.3f} ms, with 5 ms delay {late.latency_ms:.3f} ms (p99 {late.latency_p99_ms:.3f})")
    assert base < 2.0 and late.latency_p99_ms >= 5.0


def test_duplicates_are_rejected_and_counted(emu):
    link = link_to(emu, timeout=0.005)
    emu.set_faults(duplicate_pct=30.0, seed=2)
    drive(link, 300)
    assert until(lambda: link.counters["duplicate"] == emu.counters["duplicated"], 1.0, step=link.read)
    assert link.counters["duplicate"] > 0


def test_reordered_frames_are_rejected_as_out_of_order(emu):
    link = link_to(emu, timeout=0.005)
    emu.set_faults(reorder_pct=20.0, seed=3)
    drive(link, 300)
    assert link.counters["out_of_order"] > 0
    ts = []
    for _ in range(50):
        link.apply(np.zeros(2))
        ts.append(link.read().t)
    assert all(b >= a for a, b in zip(ts, ts[1:]))  # what read() gives never goes back


def test_corrupt_frames_are_rejected_by_the_decoder(emu):
    link = link_to(emu, timeout=0.005)
    emu.set_faults(corrupt_pct=30.0, seed=4)
    drive(link, 300)

    def rejected() -> int:
        return sum(link.counters[r] for r in REJECTIONS)

    assert until(lambda: rejected() == emu.counters["corrupted"], 1.0, step=link.read)
    assert link.counters["crc"] > 0


def test_freeze_is_seen_as_duplicates_then_stale(emu):
    link = link_to(emu, timeout=0.002)
    drive(link, 20)
    emu.set_faults(freeze=True)
    assert until(lambda: link.stale(), 1.0, step=lambda: drive(link, 1))
    assert link.counters["duplicate"] > 0
    assert time.monotonic() - link.last_valid_time > link.state_timeout


def test_silent_device_goes_stale_after_the_host_timeout(emu):
    link = link_to(emu, timeout=0.002)
    drive(link, 20)
    assert not link.stale()
    emu.set_faults(silent=True)
    assert until(lambda: link.stale(), 1.0, step=lambda: drive(link, 1))
    last = link.last_valid_time
    timeout = hp.host_state_timeout(link.period)
    assert timeout == pytest.approx(0.020)
    # a pure function of now − last_valid_time
    assert not link.stale(last + timeout - 1e-6) and link.stale(last + timeout + 1e-6)
    assert link.stale(last + 0.025, idle=False) and not link.stale(last + 0.025, idle=True)


def test_nan_state_is_passed_through_not_rejected(emu):
    link = link_to(emu, timeout=0.05)
    emu.set_faults(nan=True)
    link.apply(np.array([1.0, 1.0]))
    st = link.read()
    assert np.all(np.isnan(st.q)) and st.faults & hp.FAULT_ENCODER
    assert not st.status & hp.STATUS_ENABLED
    assert sum(link.counters[r] for r in REJECTIONS) == 0
    assert not link.stale()


def test_die_stops_the_emulator_and_the_link_goes_stale(emu):
    link = link_to(emu, timeout=0.002)
    drive(link, 10)
    emu.set_faults(die=True)
    assert until(lambda: not emu.alive, 1.0, step=lambda: drive(link, 1))
    assert until(lambda: link.stale(), 1.0, step=lambda: drive(link, 1))
    link.close()


def test_device_watchdog_latches_until_enable_goes_low_then_high(emu):
    link = link_to(emu, timeout=0.05)
    link.apply(np.array([3.0, -2.0]))
    assert link.read().status & hp.STATUS_ENABLED
    assert until(lambda: emu.counters["watchdog"] > 0, 1.0)  # nothing sent for 20 ms
    link.apply(np.array([3.0, -2.0]))
    st = link.read()
    assert st.faults & hp.FAULT_COMMAND_TIMEOUT and st.status & hp.STATUS_STOP_LATCHED
    assert not st.status & hp.STATUS_ENABLED and np.all(st.tau_measured == 0.0)
    assert link.heartbeat()  # enable low, stop low: clears the latch
    assert link.read().faults == 0
    link.apply(np.array([3.0, -2.0]))
    assert link.read().status & hp.STATUS_ENABLED
    assert np.array_equal(link.read().tau_measured, [3.0, -2.0])


def test_stop_latches_on_the_device(emu):
    link = link_to(emu, timeout=0.05)
    link.stop = True
    link.apply(np.array([3.0, 0.0]))
    assert link.read().status & hp.STATUS_STOP_LATCHED
    link.stop = False
    link.apply(np.array([3.0, 0.0]))  # enable high again does not undo the stop
    assert not link.read().status & hp.STATUS_ENABLED
    link.enable = False
    link.apply(np.array([3.0, 0.0]))  # enable low, stop low: the latch clears, no torque yet
    assert link.read().status & (hp.STATUS_STOP_LATCHED | hp.STATUS_ENABLED) == 0
    link.enable = True
    link.apply(np.array([3.0, 0.0]))
    assert link.read().status & hp.STATUS_ENABLED


def test_no_device_refuses_to_open():
    e = Emulator(port=0)
    port = e.port
    e.close()
    t0 = time.monotonic()
    with pytest.raises(LinkError):
        HardwareLink("127.0.0.1", port, connect_timeout=0.1)
    assert time.monotonic() - t0 < 1.0


def test_fault_injection_is_validated(emu):
    with pytest.raises(ValidationError):
        FaultInjection(drop_pct=150.0)
    with pytest.raises(ValidationError):
        FaultInjection(delay_s=-1.0)
    with pytest.raises(ValidationError):
        emu.set_faults(bogus=True)
    assert emu.set_faults(drop_pct=5.0).drop_pct == 5.0


TRIALS = 20


def test_killed_emulator_process_is_stale_within_the_timeout():
    """20 emulator processes (spawn), each driven, then SIGKILLed: time from kill to stale()."""
    ctx = mp.get_context("spawn")
    procs, ports = [], []
    for _ in range(TRIALS):
        parent, child = ctx.Pipe(duplex=False)
        p = ctx.Process(target=run_emulator, kwargs={"ready": child}, daemon=True)
        p.start()
        procs.append((p, parent))
    try:
        for p, parent in procs:
            assert parent.poll(30.0), "an emulator process did not start"
            ports.append(parent.recv())
        kill_to_stale, valid_to_stale, steps = [], [], []
        for (p, _), port in zip(procs, ports):
            link = HardwareLink("127.0.0.1", port)
            drive(link, 100)
            assert not link.stale()
            p.kill()
            t_kill = time.monotonic()
            prev, worst_step = t_kill, 0.0
            deadline = t_kill + 1.0
            while True:
                link.apply(np.zeros(2))  # the loop's tick: never raises, however dead the device
                now = time.monotonic()
                worst_step, prev = max(worst_step, now - prev), now
                if link.stale(now) or now > deadline:
                    break
            assert link.stale(now)
            kill_to_stale.append(now - t_kill)
            valid_to_stale.append(now - link.last_valid_time)
            steps.append(worst_step)
            # stale is reported no later than the timeout plus one polling step
            assert now - link.last_valid_time <= link.state_timeout + worst_step
            link.close()
            p.join(5.0)
        print(
            f"\nkill → stale over {TRIALS} trials: worst {max(kill_to_stale) * 1e3:.2f} ms, "
            f"median {statistics.median(kill_to_stale) * 1e3:.2f} ms; last valid → stale worst "
            f"{max(valid_to_stale) * 1e3:.2f} ms; worst polling step {max(steps) * 1e3:.2f} ms"
        )
    finally:
        for p, _ in procs:
            if p.is_alive():
                p.kill()
            p.join(5.0)
