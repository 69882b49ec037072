"""The host UDP link (``HardwareLink``, protocol v3) against the device emulator, over real sockets on 127.0.0.1.

No sleep is an assertion and no wall-clock figure is asserted: every wait polls a condition with
a deadline; timings are printed (and recorded as properties) only.
"""

from __future__ import annotations

import gc
import itertools
import json
import math
import multiprocessing as mp
import socket
import statistics
import time

import numpy as np
import pytest
from pydantic import ValidationError

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import FieldGains
from exoffc_core.control.velocity import VelocityEstimator
from exoffc_core.hardware import device_config as dc
from exoffc_core.hardware import protocol as hp
from exoffc_core.hardware.emulator.cli import run_emulator
from exoffc_core.hardware.emulator.device import Emulator, FaultInjection
from exoffc_core.hardware.link import HardwareLink, LinkError, LinkState
from exoffc_core.plant import Plant, PlantState, check_plant
from exoffc_core.runtime.process import LoopConfig
from exoffc_core.sim.patient import PatientModel
from exoffc_core.sim.simulated_leg import SimulatedLeg

Q0 = (math.radians(170.0), math.radians(25.0))
DECODER_REASONS = ("size", "magic", "version", "crc", "value")
SWAPPED = {"joint_order": ("knee", "hip"), "signs": (-1, 1), "offsets": (math.pi, 0.0)}


@pytest.fixture
def emu():
    e = Emulator(port=0, lockstep=True)
    yield e
    e.close()


@pytest.fixture
def free():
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
        else:
            time.sleep(0.0005)
    return cond()


def drive(link: HardwareLink, ticks: int, tau=(0.0, 0.0)) -> None:
    """``ticks`` control ticks; paced at the link's period against a free-running device."""
    t0 = time.monotonic()
    for k in range(ticks):
        link.apply(np.asarray(tau, dtype=float))
        link.read()
        if not link.lockstep:
            time.sleep(max(0.0, t0 + (k + 1) * link.period - time.monotonic()))


# -- plant contract, session, closed loop -----------------------------------------------------


def test_check_plant_passes_against_the_lockstep_emulator(emu):
    # timeout: each apply waits for its own reply, so a slow first tick (a thread switch) cannot
    # make check_plant see the same timestamp twice.
    link = link_to(emu, timeout=0.05)
    assert (
        link.capabilities.device
        and link.capabilities.ticks_are_time
        and link.lockstep
        and link.device_config.mode == "lockstep"
    )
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
    assert not emu.enabled and emu.applied_tau == (0.0, 0.0)


def test_the_link_opens_a_session_and_reports_the_device(free):
    link = link_to(free)
    assert free.session_id == link.session_id != 0 and link.device_config.session_id == link.session_id
    assert link.address == f"127.0.0.1:{free.port}" and not link.lockstep and link.calibrated
    q_min, q_max, tl = link.device_config.formulation_limits()
    assert np.allclose(np.degrees(q_min), [90.0, 0.0]) and np.allclose(np.degrees(q_max), [270.0, 120.0])
    assert link.check_limits(q_min, q_max, tl) == ""
    assert "knee" in link.check_limits(q_min, (q_max[0], math.radians(130.0)), tl)
    drive(link, 50, (1.0, 2.0))
    # Fresh once a state frame has come within the watchdog time (a scheduler pause on a busy machine may
    # leave one reading stale: the link then says so, which is right, and the next frame clears it).
    assert until(lambda: not link.link_status()["stale"], step=link.read)
    status = link.link_status()
    json.dumps(status, allow_nan=False)  # JSON-friendly: NaN became None
    assert status["mode"] == "free-running" and status["session_id"] == link.session_id
    assert status["device"]["joint_order"] == ["hip", "knee"] and status["device"]["torque_limit_Nm"] == [100.0, 100.0]
    assert "CALIBRATED" in status["status_bits"] and set(status["status_bits"]) <= set(hp.STATUS_NAMES.values())
    assert status["counters"]["accepted"] > 0 and status["quality"]["accepted"] > 0
    st = link.read()
    assert not st.device_stop and st.qd is not None and st.qd.shape == (2,)
    assert st.device_fault == bool(status["fault_bits"])  # none, unless this test paused > 20 ms (a device trip)
    link.close()


def test_free_running_states_come_without_commands_and_apply_does_not_wait(free):
    link = link_to(free)
    n = link.counters["accepted"]
    assert until(lambda: link.counters["accepted"] > n + 20, step=link.read)  # the device ticks on its own
    t = [link.read().t]
    for _ in range(200):
        link.apply(np.zeros(2))
        t.append(link.read().t)
    assert all(b >= a for a, b in itertools.pairwise(t))
    assert link.counters.get("reply_timeout", 0) == 0  # free-running never waits for a reply
    link.close()


def test_free_running_link_keeps_the_plant_contract_but_lockstep_timing(free):
    """check_plant's rules but "one new state per command" (free-running states come at the device's pace)."""
    link = link_to(free)
    assert isinstance(link, Plant) and not link.capabilities.simulated_patient and link.period == pytest.approx(1e-3)
    states = [link.read()]
    for k in range(100):
        drive(link, 1, (2.0 * math.sin(0.1 * k), -1.0))
        states.append(link.read())
    for st in states:
        assert isinstance(st, LinkState) and st.q.shape == st.tau_measured.shape == st.qd.shape == (2,)
        assert np.all(np.isfinite(st.q)) and np.all(np.abs(st.q) < 4 * math.pi) and math.isfinite(st.t)
    ts = [s.t for s in states]
    assert all(b >= a for a, b in itertools.pairwise(ts)) and ts[-1] - ts[0] > 0.05
    link.close()
    link.close()
    with pytest.raises(RuntimeError):
        link.apply(np.zeros(2))


def direct_leg() -> SimulatedLeg:
    config = LoopConfig(q0=Q0)
    path = config.build_path()
    return SimulatedLeg(
        path, config.patient, 1000.0, np.asarray(Q0), default_cycle_time=path.length / config.gains.free_speed
    )


_PATH = None


def plant_path():
    global _PATH
    if _PATH is None:
        _PATH = LoopConfig(q0=Q0).build_path()
    return _PATH


def closed_loop(plant, ticks: int, before_first=None):
    ctrl = AdaptiveFFC(plant_path(), gains=FieldGains())
    vel = VelocityEstimator(1e-3)
    qs, ds, taus = [], [], []
    for k in range(ticks):
        st = plant.read()
        tau = ctrl.step(st.q, vel.update(st.q), 1e-3)
        if k == 0 and before_first is not None:
            before_first()  # after the first (slow: gain checks) control step, before the first command
        plant.apply(tau)
        qs.append(np.array(st.q))
        taus.append(np.array(st.tau_measured))
        ds.append(ctrl.last.projection.d if ctrl.last is not None else math.nan)
    qs.append(np.array(plant.read().q))
    return np.array(qs), np.array(ds), np.array(taus)


def run_over_link(ticks: int, attempts: int = 4, **emulator):
    """The closed loop through a fresh lockstep emulator; again if the machine paused it.

    The device watchdog is loosened to 1 s here: a lockstep leg stands still between commands, and
    this test is about the loop and the mapping, not the watchdog (tests of it keep 20 ms).
    """
    for _ in range(attempts):
        with Emulator(port=0, lockstep=True, command_timeout=1.0, patient=PatientModel(), **emulator) as e:
            link = link_to(e, timeout=0.2)
            trips = []

            def first(link=link, trips=trips, e=e) -> None:
                # A heartbeat (enable low) right before the first command: it clears a device-watchdog
                # latch if building the controller or its first step took longer than 20 ms.
                link.heartbeat()
                trips.append(len(e.watchdog_trips))

            gc.collect()
            gc.disable()  # a collection of pytest's heap can pause the host for more than the device's 20 ms
            t0 = time.monotonic()
            try:
                out = closed_loop(link, ticks, before_first=first)
            finally:
                gc.enable()
            elapsed = time.monotonic() - t0
            trips.append(len(e.watchdog_trips))
            quality, counters = link.quality(), dict(link.counters)
            link.close()
        # A host pause > 20 ms trips the device mid-run, and a reply later than the timeout makes a
        # tick use the previous state: neither is the protocol's doing, so run again.
        if trips[1] == trips[0] and counters.get("reply_timeout", 0) == 0:
            assert counters["accepted"] == ticks + 2, counters
            return out, quality, elapsed
        print(f"\n(the machine paused the run: {len(e.watchdog_trips)} device trips, {counters}; run again)")
    pytest.fail(f"{attempts} runs in a row were paused > 20 ms (the machine is too loaded)")


def test_closed_loop_over_the_link_matches_the_simulated_leg_exactly(record_property):
    ticks = 2000
    (q_link, d_link, _), quality, elapsed = run_over_link(ticks)
    q_direct, _, _ = closed_loop(direct_leg(), ticks)
    assert np.max(np.abs(q_link - q_direct)) < 1e-9
    assert np.max(np.abs(d_link[1000:])) < 0.02  # the foot follows: |d| < 2 cm after 1 s
    assert np.max(np.abs(d_link[1000:])) < np.max(np.abs(d_link[:50])) + 1e-3
    record_property("ticks_per_s", round(ticks / elapsed))
    record_property("lockstep_latency_mean_ms", round(quality.latency_ms, 3))
    record_property("lockstep_latency_p99_ms", round(quality.latency_p99_ms, 3))
    print(f"\nlockstep closed loop: {ticks} ticks in {elapsed:.2f} s ({ticks / elapsed:.0f}/s); {quality}")
    assert quality.loss_pct == 0.0 and quality.rate_hz > 0


def test_the_host_mapping_makes_a_swapped_negated_offset_device_behave_identically():
    """The same closed loop, identity device vs channels swapped, one negated, one offset by 180 deg."""
    ticks = 600
    (q_a, d_a, tau_a), _, _ = run_over_link(ticks)
    (q_b, d_b, tau_b), _, _ = run_over_link(ticks, **SWAPPED)
    assert np.max(np.abs(q_a - q_b)) < 1e-9
    assert np.max(np.abs(tau_a - tau_b)) < 1e-9 and np.max(np.abs(d_a[1:] - d_b[1:])) < 1e-9
    assert np.max(np.abs(tau_b)) > 0.1  # torque did flow, through the mapping


def test_a_mapped_device_speaks_its_own_frame_on_the_wire():
    """Raw frames: channel 0 carries the knee as 180 deg - q2, channel 1 the hip; torques likewise."""
    with Emulator(port=0, lockstep=True, **SWAPPED) as e:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(2.0)
        try:
            session = dc.new_session_id()
            sock.sendto(
                dc.encode_hello(dc.HelloFrame(session, time.monotonic_ns() // 1000, 1000.0)), ("127.0.0.1", e.port)
            )
            cfg = dc.decode_config(sock.recv(2048))
            assert (cfg.session_id, cfg.joint_order, cfg.signs) == (session, ("knee", "hip"), (-1, 1))
            for seq, enable in ((0, False), (1, True)):  # enable low, then high: a fresh edge
                cmd = hp.CommandFrame(session, seq, time.monotonic_ns() // 1000, (2.0, 3.0), enable=enable)
                sock.sendto(hp.encode_command(cmd), ("127.0.0.1", e.port))
                f = hp.decode_state(sock.recv(2048))
                assert f.session_id == session and f.echo_seq == seq and f.echo_host_time_us == cmd.host_time_us
        finally:
            sock.close()
        leg = e.leg.read()
        assert f.status & hp.STATUS_ENABLED and e.applied_tau == (2.0, 3.0) == f.tau_measured
        assert f.q == pytest.approx((math.pi - leg.q[1], leg.q[0]), abs=1e-12)
        assert np.array_equal(leg.tau_measured, [3.0, -2.0])  # hip = +tau[1], knee = -tau[0]


# -- injected faults: detected, counted, never raising (free-running) --------------------------


def test_drop_is_counted_as_loss_and_gaps(free):
    link = link_to(free)
    free.set_faults(drop_pct=20.0, seed=1)
    drive(link, 400)
    q = link.quality()
    free.set_faults(drop_pct=0.0)
    assert until(lambda: link.counters["seq_gap"] == free.counters["dropped"], step=link.read)
    assert 5.0 < q.loss_pct < 40.0 and link.counters["seq_gap"] > 0, q


def test_delay_raises_latency(free, record_property):
    link = link_to(free)
    drive(link, 300)
    base = link.quality()
    free.set_faults(delay_s=0.005)
    drive(link, 600)
    late = link.quality()
    print(f"\nfree-running round trip: no delay {base.latency_ms:.3f} ms (p99 {base.latency_p99_ms:.3f}); "
          f"5 ms delay {late.latency_ms:.3f} ms (p99 {late.latency_p99_ms:.3f})")  # fmt: skip
    record_property("free_running_latency_mean_ms", round(base.latency_ms, 3))
    record_property("free_running_latency_p99_ms", round(base.latency_p99_ms, 3))
    assert late.latency_p99_ms >= 5.0  # a lower bound by construction, not a timing
    link.close()


def test_duplicates_are_rejected_and_counted(free):
    link = link_to(free)
    free.set_faults(duplicate_pct=30.0, seed=2)
    drive(link, 300)
    free.set_faults(duplicate_pct=0.0)
    assert until(lambda: link.counters["duplicate"] == free.counters["duplicated"], step=link.read)
    assert link.counters["duplicate"] > 0


def test_reordered_frames_are_rejected_as_out_of_order(free):
    link = link_to(free)
    free.set_faults(reorder_pct=20.0, seed=3)
    ts = []
    for _ in range(300):
        drive(link, 1)
        ts.append(link.read().t)
    assert link.counters["out_of_order"] > 0
    assert link.counters["out_of_order"] <= free.counters["reordered"]
    assert all(b >= a for a, b in itertools.pairwise(ts))  # what read() gives never goes back


def test_corrupt_frames_are_rejected_by_the_decoder(free):
    link = link_to(free)
    free.set_faults(corrupt_pct=30.0, seed=4)
    drive(link, 300)
    free.set_faults(corrupt_pct=0.0)

    def rejected() -> int:
        return sum(link.counters[r] for r in DECODER_REASONS)

    assert until(lambda: rejected() == free.counters["corrupted"], step=link.read)
    assert link.counters["crc"] > 0


def test_wrong_session_frames_are_rejected_and_counted(free):
    link = link_to(free)
    free.set_faults(wrong_session_pct=25.0, seed=5)
    drive(link, 300)
    free.set_faults(wrong_session_pct=0.0)
    assert until(lambda: link.counters["session"] == free.counters["wrong_session"], step=link.read)
    assert link.counters["session"] > 0 and sum(link.counters[r] for r in DECODER_REASONS) == 0


def test_a_second_host_takes_the_device_and_the_first_is_rejected_by_session(free):
    first = link_to(free)
    drive(first, 20, (2.0, 0.0))
    second = link_to(free)  # a host restarted: new hello, new session
    assert free.session_id == second.session_id != first.session_id
    assert not free.enabled and free.counters["session_start"] == 2
    before = free.counters["session"]
    drive(first, 20, (2.0, 0.0))
    assert until(lambda: free.counters["session"] >= before + 20)  # the old session's commands
    assert not free.enabled and free.applied_tau == (0.0, 0.0)
    n = first.counters["accepted"]
    drive(first, 20)
    assert first.counters["accepted"] == n  # the device now sends to the second host only
    second.close()
    first.close()


def test_freeze_is_seen_as_duplicates_then_stale(free):
    link = link_to(free)
    drive(link, 20)
    free.set_faults(freeze=True)
    assert until(lambda: link.stale() and link.counters["duplicate"] > 0, 1.0, step=lambda: drive(link, 1))
    assert time.monotonic() - link.last_valid_time > link.state_timeout


def test_silent_device_goes_stale(free):
    link = link_to(free)
    drive(link, 20)
    assert not link.stale()
    free.set_faults(silent=True)
    assert until(lambda: link.stale(), 1.0, step=lambda: drive(link, 1))
    assert sum(link.counters[r] for r in DECODER_REASONS) == 0


def test_a_silence_is_a_gap_of_the_stream_and_a_host_that_looked_away_is_not(free):
    """The link's gap record (shown on the dashboard, quoted when the watchdog latches): a device silent for 60 ms
    is one gap over the 10 ms watchdog time; a host that did not read for 60 ms finds the states waiting in its
    socket, and that gap is the host's, so it is not the stream's."""
    link = link_to(free)
    drive(link, 50)
    away_from = time.monotonic()
    time.sleep(0.06)  # the host looks away: the device streams on
    drive(link, 50)
    g = link.link_status()["gaps"]
    # Not the 60 ms away (a loaded machine may delay the emulator's own thread past 10 ms meanwhile: such a gap counts).
    assert g["longest_ever_ms"] < 55.0, g
    assert link.last_valid_time > away_from
    free.set_faults(silent=True)
    t0 = time.monotonic()
    until(lambda: time.monotonic() - t0 > 0.06, 1.0, step=lambda: drive(link, 1))
    free.set_faults(silent=False)
    assert until(lambda: not link.stale(), 1.0, step=lambda: drive(link, 1))
    g = link.link_status()["gaps"]
    assert g["count"] >= 1 and g["longest_ms"] >= 55.0 and g["over_ms"] == pytest.approx(10.0), g
    assert g["last_ago_s"] < 1.0


def test_nan_state_is_passed_through_not_rejected(free):
    link = link_to(free)
    free.set_faults(nan=True)
    assert until(lambda: np.all(np.isnan(link.read().q)), step=lambda: drive(link, 1, (1.0, 1.0)))
    st = link.read()
    assert st.faults & hp.FAULT_ENCODER and st.device_fault and not st.status & hp.STATUS_ENABLED
    assert sum(link.counters[r] for r in DECODER_REASONS) == 0 and not link.stale()
    json.dumps(link.link_status(), allow_nan=False)


def test_stop_button_is_a_device_stop(free):
    link = link_to(free)
    free.set_faults(stop_button=True)
    assert until(lambda: link.read().device_stop, step=lambda: drive(link, 1, (1.0, 0.0)))
    assert not link.read().status & hp.STATUS_ENABLED and "STOP_BUTTON" in link.link_status()["status_bits"]


def test_die_stops_the_emulator_and_the_link_goes_stale(free):
    link = link_to(free)
    drive(link, 10)
    free.set_faults(die=True)
    assert until(lambda: not free.alive, 1.0, step=lambda: drive(link, 1))
    assert until(lambda: link.stale(), 1.0, step=lambda: drive(link, 1))
    link.close()


# -- watchdogs, latch ---------------------------------------------------------------------------


def test_host_staleness_is_a_pure_function_of_now(free):
    link = link_to(free)
    timeout = hp.host_state_timeout(link.period)
    assert timeout == link.state_timeout == pytest.approx(0.010)
    assert link.idle_timeout == pytest.approx(0.030)
    free.set_faults(silent=True)
    time.sleep(0.005)
    link.read()
    last = link.last_valid_time
    assert not link.stale(last) and not link.stale(last + timeout - 1e-6) and link.stale(last + timeout + 1e-6)
    assert link.stale(last + 0.025, idle=False) and not link.stale(last + 0.025, idle=True)
    assert link.stale(last + 0.031, idle=True)
    assert link.link_status(now=last + 0.5)["stale"] and link.link_status(now=last + 0.002)["age_ms"] == pytest.approx(
        2.0
    )


def test_device_watchdog_trips_on_the_device_clock_and_latches_until_an_enable_edge(free):
    link = link_to(free)
    for attempt in range(5):  # an attempt in which this test thread itself paused > 20 ms does not count
        drive(link, 30, (3.0, -2.0))
        assert until(lambda: free.enabled and free.applied_tau == (3.0, -2.0), step=lambda: drive(link, 1, (3.0, -2.0)))
        n = len(free.watchdog_trips)
        assert until(lambda n=n: len(free.watchdog_trips) > n)  # nothing sent for 20 ms
        last_valid, trip = free.watchdog_trips[-1]
        period_us = round(free.period * 1e6)
        assert 20_000 < trip - last_valid <= 20_000 + period_us, free.watchdog_trips
        assert free.applied_tau == (0.0, 0.0) and not free.enabled
        assert until(lambda: link.read().faults & hp.FAULT_COMMAND_TIMEOUT)
        st = link.read()
        assert st.device_fault and st.status & hp.STATUS_STOP_LATCHED and np.all(st.tau_measured == 0.0)
        trips = len(free.watchdog_trips)
        commands = free.counters["command"]
        link.apply(np.array([3.0, -2.0]))  # enable high alone does not bring torque back
        ok = until(lambda c=commands: free.counters["command"] > c, 0.1)  # the device took it
        t = free.ticks
        until(lambda t=t: free.ticks >= t + 3)
        latched = not free.enabled and free.applied_tau == (0.0, 0.0) and free.latched
        link.heartbeat()  # enable low: the edge's first half clears the latch
        until(lambda: not free.latched)
        drive(link, 5, (3.0, -2.0))  # enable high again
        back = until(lambda: free.enabled and free.applied_tau == (3.0, -2.0), step=lambda: drive(link, 1, (3.0, -2.0)))
        if len(free.watchdog_trips) == trips:
            assert ok and latched and back and free.fault_bits == 0
            assert not link.read().device_fault or until(lambda: not link.read().device_fault)
            print(f"\ndevice watchdog trip (device clock): last valid {last_valid} us, trip {trip} us, "
                  f"after {(trip - last_valid) / 1e3:.3f} ms (attempt {attempt + 1})")  # fmt: skip
            return
    pytest.fail("every attempt saw a watchdog trip the test did not cause (host thread paused > 20 ms)")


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


# -- opening the link: refusals -----------------------------------------------------------------


def test_no_device_refuses_to_open():
    e = Emulator(port=0)
    port = e.port
    e.close()
    with pytest.raises(LinkError, match="no CONFIG"):
        HardwareLink("127.0.0.1", port, connect_timeout=0.1)


def test_a_device_of_another_rate_is_refused(free):
    with pytest.raises(LinkError, match="1000 Hz, the host at 500 Hz"):
        HardwareLink("127.0.0.1", free.port, rate_hz=500.0, connect_timeout=0.5)


def test_a_device_of_another_protocol_version_is_refused():
    """A fake device answering every hello with a CONFIG of version 4 (resealed)."""
    import threading
    import zlib

    dev = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dev.bind(("127.0.0.1", 0))
    dev.settimeout(0.05)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                data, addr = dev.recvfrom(2048)
            except OSError:
                continue
            hello = dc.decode_hello(data)
            cfg = bytearray(dc.encode_config(dc.DeviceConfig(hello.session_id, "lockstep", 1000.0)))
            cfg[4] = 4
            cfg[-4:] = zlib.crc32(bytes(cfg[:-4])).to_bytes(4, "little")
            dev.sendto(bytes(cfg), addr)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        with pytest.raises(LinkError, match=r"protocol version \[4\], exoffc speaks 3"):
            HardwareLink("127.0.0.1", dev.getsockname()[1], connect_timeout=0.2)
    finally:
        stop.set()
        th.join(1.0)
        dev.close()


def test_fault_injection_is_validated(free):
    with pytest.raises(ValidationError):
        FaultInjection(drop_pct=150.0)
    with pytest.raises(ValidationError):
        FaultInjection(delay_s=-1.0)
    with pytest.raises(ValidationError):
        free.set_faults(bogus=True)
    assert free.set_faults(drop_pct=5.0).drop_pct == 5.0


# -- a killed device process --------------------------------------------------------------------

TRIALS = 10


@pytest.mark.slow
@pytest.mark.realtime  # milliseconds on the wall clock: it runs in CI's quiet run, not beside the xdist workers
def test_killed_emulator_process_is_stale_within_the_timeout():
    """Emulator processes (spawn), each driven, then SIGKILLed: time from kill to stale()."""
    ctx = mp.get_context("spawn")
    procs, ports = [], []
    for _ in range(TRIALS):
        parent, child = ctx.Pipe(duplex=False)
        p = ctx.Process(target=run_emulator, kwargs={"ready": child}, daemon=True)
        p.start()
        procs.append((p, parent))
    try:
        for _p, parent in procs:
            assert parent.poll(60.0), "an emulator process did not start"
            ports.append(parent.recv())
        kill_to_stale, valid_to_stale, steps = [], [], []
        for (p, _), port in zip(procs, ports):
            link = HardwareLink("127.0.0.1", port)
            drive(link, 100)
            for _ in range(100):  # fresh right before the kill: a busy machine can hold this process past the timeout
                checked = time.monotonic()
                if not link.stale(checked):
                    break
                drive(link, 5)
            else:
                pytest.fail("the link was never fresh before the kill")
            p.kill()
            t_kill = time.monotonic()
            # The polling steps count from the last check that found the link fresh: a busy machine may
            # hold this process between that check and the kill for a good part of the timeout.
            prev, worst_step = checked, 0.0
            deadline = t_kill + 1.0
            while True:
                link.apply(np.zeros(2))  # the loop's tick: never raises, however dead the device
                link.read()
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


def test_a_command_with_the_session_id_from_another_address_is_ignored_by_the_device(free):
    """After HELLO the device takes commands only from the host that sent it: a frame with the right session id,
    a fresh seq and time and torque enabled, sent from another socket, is counted as foreign, is not taken as a
    command, gets no reply and moves no drive; the host's own commands still work."""
    link = link_to(free)
    drive(link, 20)
    # The host's last commands may still be in the device's socket: count once the count holds for 0.2 s.
    accepted, since = -1, time.monotonic()
    while time.monotonic() - since < 0.2:
        if free.counters["command"] != accepted:
            accepted, since = free.counters["command"], time.monotonic()
        time.sleep(0.01)
    rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rogue.bind(("127.0.0.1", 0))
    rogue.settimeout(0.5)
    try:
        seq = 2**31  # no relation to the host's seq: the address is checked before seq and time
        for k in range(5):
            cmd = hp.CommandFrame(free.session_id, seq + k, time.monotonic_ns() // 1000, (9.0, 9.0), enable=True)
            rogue.sendto(hp.encode_command(cmd), ("127.0.0.1", free.port))
        assert until(lambda: free.counters["foreign"] == 5)
        assert free.counters["command"] == accepted, "none of them was taken as a command"
        assert 9.0 not in free.applied_tau
        with pytest.raises(TimeoutError):  # nothing comes back to the other address
            rogue.recvfrom(2048)
    finally:
        rogue.close()
    drive(link, 20, (2.0, 0.0))
    assert until(lambda: free.counters["command"] > accepted + 10) and free.counters["foreign"] == 5
    link.close()


def test_a_lockstep_heartbeat_reply_reports_the_torque_the_drive_produces_then_none():
    """A heartbeat keeps the link alive without torque: the lockstep device's drive is off while it answers, so
    the measured torque in its reply is zero, not the last command's (which a host reading tau_measured would
    take for torque still flowing). The command's own reply reports the torque it applied."""
    with Emulator(port=0, lockstep=True, command_timeout=1.0) as e:
        link = link_to(e, timeout=0.2)
        link.enable = True
        link.apply(np.array([6.0, -3.0]))
        applied = link.read().tau_measured
        np.testing.assert_allclose(applied, [6.0, -3.0], atol=1e-12)
        assert link.heartbeat(), "the heartbeat got its reply"
        np.testing.assert_array_equal(link.read().tau_measured, [0.0, 0.0])
        link.close()


@pytest.mark.parametrize("tau", [(150.0, 0.0), (0.0, -1e6), (100.000001, 0.0)])
def test_a_command_over_the_devices_torque_limit_is_never_applied_and_latches_a_fault(tau):
    """The device enforces its CONFIG's torque limit (100 N·m here), as the protocol document says: a command over
    it is not applied (not even clipped), FAULT_OVERCURRENT latches with zero torque, and only a fresh enable edge
    with every cause gone brings torque back. Before, the emulator applied 150 and 1e6 N·m with no fault bit."""
    with Emulator(port=0, lockstep=True, command_timeout=1.0, torque_limit=(100.0, 100.0)) as e:
        link = link_to(e, timeout=0.2)
        link.enable = True
        link.apply(np.array([99.0, -99.0]))
        np.testing.assert_allclose(link.read().tau_measured, [99.0, -99.0])
        link.apply(np.array(tau))
        st = link.read()
        np.testing.assert_array_equal(st.tau_measured, [0.0, 0.0])
        assert st.faults & hp.FAULT_OVERCURRENT and st.status & hp.STATUS_STOP_LATCHED and st.device_fault
        assert max(abs(t) for t in e.applied_tau) <= 100.0 and e.counters["over_torque"] == 1
        link.apply(np.array([10.0, 0.0]))
        np.testing.assert_array_equal(link.read().tau_measured, [0.0, 0.0], err_msg="latched: enable must go low first")
        link.enable = False
        link.apply(np.zeros(2))
        link.enable = True
        link.apply(np.array([10.0, 0.0]))
        st = link.read()
        np.testing.assert_allclose(st.tau_measured, [10.0, 0.0])
        assert st.faults == 0 and not st.status & hp.STATUS_STOP_LATCHED
        link.close()


def test_a_joint_driven_onto_its_end_stop_latches_the_joint_limit_fault_and_zero_torque():
    """The device's hard end-stop switches: driven onto the end of its CONFIG's range (the knee at 20° here) with
    the drives on, the device latches FAULT_JOINT_LIMIT and applies zero torque until a fresh enable edge; a leg
    that rests on a stop with the drives off is no fault. Before, the emulator never set the fault."""
    q_min = (math.radians(100.0), math.radians(20.0))
    with Emulator(port=0, lockstep=True, command_timeout=1.0, q_min=q_min) as e:
        link = link_to(e, timeout=0.2)
        link.enable = True
        for _ in range(3000):  # knee extension torque: the knee straightens onto its 20° stop
            link.apply(np.array([0.0, -30.0]))
            st = link.read()
            if st.faults:
                break
        assert st.faults == hp.FAULT_JOINT_LIMIT and st.device_fault and st.status & hp.STATUS_STOP_LATCHED
        np.testing.assert_array_equal(st.tau_measured, [0.0, 0.0])
        assert e.counters["end_stop"] == 1 and math.degrees(e.leg.x[1]) == pytest.approx(20.0)
        link.apply(np.array([0.0, 5.0]))
        np.testing.assert_array_equal(link.read().tau_measured, [0.0, 0.0], err_msg="latched: enable must go low")
        # Drives off: resting on the stop is no fault, and the enable edge's low half clears the latch.
        link.enable = False
        for _ in range(5):
            link.apply(np.zeros(2))
        assert link.read().faults == 0 and e.counters["end_stop"] == 1
        link.enable = True
        link.apply(np.array([0.0, 20.0]))  # flexing, off the stop
        st = link.read()
        np.testing.assert_allclose(st.tau_measured, [0.0, 20.0])
        assert st.faults == 0
        link.close()
