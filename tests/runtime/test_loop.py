"""ControlLoop: determinism on a fake clock, tick-boundary commands, telemetry, zero torque on stop and on errors."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from stand_ins import HardwareStandIn

from exoffc_core import FieldGains
from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import check_sampled
from exoffc_core.errors import GainSetNotAllowed, InvalidParameter
from exoffc_core.model.kinematics import foot_position
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop import ControlLoop, FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import FLAG_FAULT, FLAG_PAUSED, column
from exoffc_core.safety.supervise import Fault
from exoffc_core.sim.patient import PatientModel


def fast_loop(**kw) -> ControlLoop:
    history = kw.pop("history_seconds", 10.0)
    return build_loop(LoopConfig(history_seconds=history, **kw), clock=FakeClock())


def test_runs_are_deterministic_on_a_fake_clock():
    cfg = {"patient": PatientModel(effort=0.3, sensor_noise=1e-4, torque_noise=0.5, seed=7)}
    a, b = fast_loop(**cfg), fast_loop(**cfg)
    a.run_for(1.5)
    b.run_for(1.5)
    np.testing.assert_array_equal(a.history(), b.history())


def test_commands_take_effect_exactly_at_a_tick_boundary():
    loop = fast_loop(ramp_seconds=0.0)
    loop.run_for(0.1)
    pending = loop.submit(C.SetAssistance(0.5))
    k = loop.tick_count
    loop.step()
    result = pending.result(0)
    assert result.accepted and result.tick == k
    h = loop.history()
    ticks, level = column(h, "tick"), column(h, "assistance")
    assert np.all(level[ticks < k] == 1.0) and np.all(level[ticks >= k] == 0.5)


def test_a_preset_load_is_one_command_applied_whole_at_one_tick():
    """Gains, both levels, the patient and â all change at the same tick boundary."""
    loop = fast_loop(ramp_seconds=0.0)
    loop.run_for(0.1)
    before = loop.status()
    gains = FieldGains().replace(tunnel_half_width=0.03, tangential_push=35.0)
    patient = PatientModel(effort=0.4)
    a_hat = tuple(float(i) for i in range(1, 9))
    pending = loop.submit(C.LoadSettings(gains, 0.6, 0.7, patient=patient, a_hat=a_hat))
    k = loop.tick_count
    loop.step()
    assert pending.result(0).accepted and pending.result(0).tick == k
    after = loop.status()
    assert (after.gains, after.assistance, after.compensation, after.patient) == (gains, 0.6, 0.7, patient)
    assert before.gains != gains and before.patient != patient
    h = loop.history()
    ticks = column(h, "tick")
    for name, old, new in (("assistance", 1.0, 0.6), ("compensation", 1.0, 0.7), ("tunnel_half_width", 0.05, 0.03)):
        v = column(h, name)
        assert np.all(v[ticks < k] == old) and np.all(v[ticks >= k] == pytest.approx(new)), name
    # â restarted from the preset's at that tick (one adaptation step taken since)
    np.testing.assert_allclose(column(h, "a_hat")[ticks == k][0], a_hat, atol=1e-3)


def test_a_refused_preset_load_changes_nothing():
    """Gains that fail the 1 kHz check: the whole load is refused, the levels and patient included."""
    loop = fast_loop(ramp_seconds=0.0)
    loop.run_for(0.05)
    before = loop.status()
    too_stiff = FieldGains().replace(tangential_damping=5000.0)
    with pytest.raises(GainSetNotAllowed):  # the gain set itself is valid; only the loop's rate refuses it
        check_sampled(too_stiff, 1000.0)
    pending = loop.submit(C.LoadSettings(too_stiff, 0.2, 0.3, patient=PatientModel(effort=0.9)))
    loop.step()
    result = pending.result(0)
    assert not result.accepted and result.reason
    after = loop.status()
    assert (after.gains, after.assistance, after.compensation, after.patient) == (
        before.gains,
        before.assistance,
        before.compensation,
        before.patient,
    )


def test_a_command_from_another_thread_never_tears_a_tick():
    """Two gain sets alternate from a second thread; every row's field force matches one whole set."""
    sets = [FieldGains(), FieldGains().replace(tunnel_half_width=0.02, tangential_push=30.0)]
    loop = build_loop(LoopConfig(history_seconds=30.0, ramp_seconds=0.0), clock=FakeClock())
    stop = threading.Event()

    def hammer():
        i = 0
        while not stop.is_set():
            loop.submit(C.SetGains(sets[i % 2]))
            i += 1
            time.sleep(0.0005)

    loop.start()
    t = threading.Thread(target=hammer)
    t.start()
    time.sleep(1.5)
    stop.set()
    t.join()
    loop.stop()
    h = loop.history()
    d, v_t, ft = column(h, "d"), column(h, "v_m")[:, 0], column(h, "F_total")[:, 0]
    width = column(h, "tunnel_half_width")
    by_width = {g.tunnel_half_width: g for g in sets}
    assert set(np.unique(width)) == set(by_width), "both sets were applied"
    for i in np.flatnonzero(np.isfinite(d)):
        g = by_width[width[i]]
        want = (g.tangential_push - g.tangential_damping * v_t[i]) if abs(d[i]) <= g.tunnel_half_width else 0.0
        assert ft[i] == pytest.approx(want, abs=1e-9)


def test_telemetry_matches_the_plant_and_the_ring_keeps_the_last_n_seconds():
    loop = fast_loop(history_seconds=0.5)
    loop.run_for(1.2)
    h = loop.history()
    assert h.shape[0] == 500
    ticks = column(h, "tick")
    np.testing.assert_array_equal(ticks, np.arange(700, 1200))
    latest = loop.latest()
    state = loop.plant.read()
    assert latest.tick == 1199
    l1, l2 = loop.controller.path.l1, loop.controller.path.l2
    for row in h[::50]:
        np.testing.assert_allclose(
            column(row[None], "foot")[0], foot_position(l1, l2, column(row[None], "q")[0]), atol=1e-12
        )
    # The last published q is the sensor reading before the last apply; the plant has moved on one period.
    assert state.t == pytest.approx(latest.t + loop.period)
    assert loop.history(0.1).shape[0] == 100


def test_pause_freezes_the_simulated_leg_and_the_estimate():
    loop = fast_loop()
    loop.run_for(0.5)
    loop.submit(C.Pause())
    loop.step()
    q0, a0 = loop.plant.read().q, loop.controller.a_hat
    loop.run_for(0.3)
    assert loop.latest().flag(FLAG_PAUSED)
    np.testing.assert_array_equal(loop.plant.read().q, q0)
    np.testing.assert_array_equal(loop.controller.a_hat, a0)
    assert np.all(loop.latest().tau == 0.0)
    loop.submit(C.Stop())  # held still disarmed and faulted too: an operator resets its pose, then arms
    loop.run_for(0.3)
    np.testing.assert_array_equal(loop.plant.read().q, q0)
    loop.submit(C.ResetFault())
    loop.submit(C.Arm())
    loop.submit(C.Resume())
    loop.run_for(0.1)
    assert not loop.latest().flag(FLAG_PAUSED)
    assert not np.array_equal(loop.plant.read().q, q0)


def test_rejected_commands_give_a_reason():
    loop = fast_loop()
    bad = loop.submit(C.SetGains(FieldGains.paper()))
    loop.step()
    r = bad.result(0)
    assert not r.accepted and "continuous" in r.reason
    with pytest.raises(Exception, match="level"):
        C.SetAssistance(1.5)
    other = PatientModel(anthropometry={"body_mass": 60.0, "height": 1.6})
    p = loop.submit(C.SetPatient(other))
    loop.step()
    assert not p.result(0).accepted and "does not match the path" in p.result(0).reason


def hardware_loop(plant: HardwareStandIn, arm: bool = True) -> ControlLoop:
    """A loop on the stand-in (its clock), armed unless ``arm`` is False (hardware starts disarmed)."""
    from exoffc_core import GaitPath

    loop = ControlLoop(plant, AdaptiveFFC(GaitPath.normative()), clock=plant.clock)
    assert not loop.armed, "hardware starts disarmed"
    if arm:
        loop.submit(C.Arm())
    return loop


def test_simulation_only_commands_are_rejected_on_hardware():
    loop = hardware_loop(HardwareStandIn())
    pendings = [loop.submit(c) for c in (C.ResetPose((3.0, 0.4)), C.Push(10.0, 0.0, 0.1), C.SetSpeedFactor(2.0),
                                         C.SetMode("known"), C.SetPatient(PatientModel()),
                                         C.LoadSettings(FieldGains(), 0.5, 0.5, patient=PatientModel()),
                                         C.SetAssistance(0.5),
                                         C.LoadSettings(FieldGains(), 0.4, 0.5))]  # fmt: skip
    loop.step()
    results = [p.result(0) for p in pendings]
    assert [r.accepted for r in results] == [False, False, False, False, False, False, True, True]
    assert all("simulated leg only" in r.reason for r in results[:6])
    assert loop.status().assistance == 0.4, "a load without a simulated patient applies on hardware"


def test_zero_torque_on_stop():
    plant = HardwareStandIn()
    loop = hardware_loop(plant)
    loop.run_for(0.6)  # through the arming ramp
    assert np.any(np.abs(plant.sent[-1]) > 0.0) and plant.enables[-1]
    loop.stop()
    np.testing.assert_array_equal(plant.sent[-1], np.zeros(2))
    assert not plant.enables[-1], "and the device is told to disable"


def test_zero_torque_on_an_exception_inside_the_loop():
    plant = HardwareStandIn()
    plant.fail_at = 40
    loop = hardware_loop(plant)
    loop.start()
    for _ in range(200):
        if not loop.running:
            break
        time.sleep(0.01)
    assert not loop.running, "the loop stopped on the exception"
    assert loop.fault is not None and "exception" in loop.fault and "sensor bus error" in loop.fault
    np.testing.assert_array_equal(plant.sent[-1], np.zeros(2))
    assert np.any(np.abs(np.array(plant.sent[:-2])) > 0.0)
    last = loop.latest()  # the death is visible in the telemetry, not only in a log
    assert last.flag(FLAG_FAULT) and np.all(last.tau == 0.0)
    with pytest.raises(RuntimeError, match="ended"):
        loop.start()


def test_zero_torque_on_an_exception_under_the_fast_clock():
    plant = HardwareStandIn()
    plant.fail_at = 40
    loop = hardware_loop(plant)
    with pytest.raises(OSError, match="injected"):
        loop.run_for(0.1)
    np.testing.assert_array_equal(plant.sent[-1], np.zeros(2))
    assert loop.fault is not None and loop.latest().flag(FLAG_FAULT)


def test_a_malformed_command_is_refused_and_the_loop_runs_on():
    loop = fast_loop()
    loop.run_for(0.05)
    with pytest.raises(Exception, match="FieldGains"):
        C.SetGains(None)  # type: ignore[arg-type]
    not_a_command = loop.submit("SetAssistance 0.5")  # type: ignore[arg-type]
    assert not not_a_command.result(0).accepted
    broken = loop.submit(C.ResetPose((3.0, 0.5)))
    object.__setattr__(broken.command, "q", None)  # corrupted after validation: a TypeError in the tick
    loop.run_for(0.05)
    r = broken.result(0)
    assert not r.accepted and "q must be two finite joint angles" in r.reason

    class Unknown(C.Command):
        pass

    unknown = loop.submit(Unknown())
    loop.run_for(0.01)
    assert not unknown.result(0).accepted and "unknown command" in unknown.result(0).reason
    assert loop.fault is None and loop.latest().tick == loop.tick_count - 1


def test_fault_latches_zero_torque_until_reset():
    loop = fast_loop()
    loop.run_for(0.2)
    loop.fault = "injected"
    loop.run_for(0.05)
    assert loop.latest().flag(FLAG_FAULT) and np.all(loop.latest().tau == 0.0)
    loop.submit(C.ResetFault())
    loop.run_for(0.05)
    assert not loop.latest().flag(FLAG_FAULT) and np.all(loop.latest().tau == 0.0), "reset alone does not re-arm"
    loop.submit(C.Arm())
    loop.run_for(0.05)
    assert not loop.latest().flag(FLAG_FAULT) and np.any(loop.latest().tau != 0.0)


@pytest.mark.slow
def test_push_moves_the_foot_off_the_path():
    """A push against an otherwise identical run: the foot is displaced while the push lasts, then recovers."""
    pushed, free = fast_loop(), fast_loop()
    for loop in (pushed, free):
        loop.run_for(3.0)
    pushed.submit(C.Push(120.0, np.pi / 2, 0.3))  # 120 N forward for 0.3 s
    for loop in (pushed, free):
        loop.run_for(3.0)
    h_p, h_f = pushed.history(3.0), free.history(3.0)
    flags = column(h_p, "flags").astype(int)
    assert abs(np.count_nonzero(flags & 16) - 300) <= 1  # FLAG_PUSHING for 0.3 s (± the publishing tick)
    gap = np.linalg.norm(column(h_p, "foot") - column(h_f, "foot"), axis=1)
    assert np.max(gap[:400]) > 0.01
    assert abs(column(h_p, "d")[-1]) < FieldGains().tunnel_half_width


def test_a_violent_push_trips_the_supervisors_protective_stop():
    """200 N for 0.3 s swings the hip past its 6 rad/s velocity limit: zero torque from that tick, latched."""
    loop = fast_loop()
    loop.run_for(3.0)
    loop.submit(C.Push(200.0, np.pi / 2, 0.3))
    loop.run_for(1.0)
    h = loop.history(1.0)
    latched = column(h, "latched").astype(int)
    first = int(np.argmax(latched != 0))
    assert latched[first] == Fault.VELOCITY and np.all(latched[first:] == Fault.VELOCITY)
    qd = column(h, "qd")
    assert np.max(np.abs(qd[first])) > 6.0 and np.all(np.abs(qd[:first, 0]) <= 6.0)
    np.testing.assert_array_equal(column(h, "tau")[first:], 0.0)
    assert "VELOCITY" in loop.fault and not loop.armed
    assert loop.status().fault_log[-1]["cause"] == "VELOCITY"


def test_reset_pose_and_mode_change_are_applied():
    loop = fast_loop()
    loop.run_for(0.3)
    loop.submit(C.ResetPose((3.1, 0.6)))
    loop.submit(C.SetMode("known"))
    loop.step()
    row = loop.history(0.001)[0]
    np.testing.assert_allclose(column(row[None], "q")[0], [3.1, 0.6])
    np.testing.assert_array_equal(loop.controller.a_hat, loop.plant.theta)


@pytest.mark.parametrize("effort", [0.0, 1.0])
def test_simulated_leg_in_the_loop_is_the_core_plant(effort):
    """The loop's leg is the core's RK4 plant (4 substeps per sample) under the torques the telemetry
    reports: the robot's τ of each tick plus the patient's torque held over the same period."""
    from exoffc_core.model.leg_model import LegModel
    from exoffc_core.sim.plant_kernels import rk4_period

    loop = fast_loop(patient=PatientModel(effort=effort))
    loop.run_for(0.5)
    h = loop.history()
    leg = LegModel(PatientModel(effort=effort).leg_params())
    tau, tau_p, q_tel = column(h, "tau"), column(h, "tau_patient"), column(h, "q")
    q, qd = np.asarray(LoopConfig().q0, dtype=float), np.zeros(2)
    assert (effort == 0.0) == bool(np.all(tau_p == 0.0))
    for k in range(len(h) - 1):
        np.testing.assert_allclose(q_tel[k], q, atol=1e-10)
        total = tau[k] + tau_p[k + 1]  # row k+1 reports the patient's torque over period k
        y = rk4_period(tuple(leg.theta), leg.l1, *q, *qd, *total, loop.period, 4)
        q, qd = np.array(y[:2]), np.array(y[2:])


def test_recording_through_the_loop_round_trips_rows_and_events(tmp_path):
    from exoffc_core.runtime.recording_file import load_recording

    loop = fast_loop()
    loop.run_for(0.2)
    loop.submit(C.StartRecording(str(tmp_path), "session1", sender="clinician-A"))
    loop.run_for(0.5)
    loop.submit(C.SetAssistance(0.6, sender="clinician-A"))
    loop.run_for(0.3)
    loop.fault = "injected for the test"
    loop.run_for(0.1)
    loop.submit(C.ResetFault(sender="operator"))
    loop.submit(C.Arm(sender="operator"))
    loop.run_for(0.1)
    expected = loop.history(1.0)[-1000:]
    stopping = loop.submit(C.StopRecording())
    loop.step()
    assert stopping.result(0).accepted
    for _ in range(200):
        if (tmp_path / "session1.json").exists() and load_recording(tmp_path / "session1.json").finished:
            break
        time.sleep(0.02)
    rec = load_recording(tmp_path / "session1.json")
    assert rec.rows.shape[0] == 1000
    np.testing.assert_array_equal(rec.rows, expected)
    kinds = [(e["kind"], e["sender"]) for e in rec.events]
    assert ("SetAssistance", "clinician-A") in kinds
    assert ("fault", "loop") in kinds and ("ResetFault", "operator") in kinds and ("fault_cleared", "loop") in kinds
    assert rec.settings["gains"]["tangential_push"] == 50.0 and rec.settings["plant"] == "simulated"
    times = [e["t"] for e in rec.events]
    assert times == sorted(times)


def test_a_realtime_priority_outside_1_to_99_is_refused_when_the_loop_is_built():
    """Refused at once with a clear error, not later inside the loop's thread."""
    for bad in (0, 100, -1):
        with pytest.raises(InvalidParameter, match="1–99"):
            build_loop(LoopConfig(realtime_priority=bad), clock=FakeClock())
    assert build_loop(LoopConfig(realtime_priority=99), clock=FakeClock()).realtime_priority == 99


def test_a_re_arm_takes_the_phase_from_the_global_projection_not_the_stale_one():
    """Issue 16's defect: after 1.5 s disarmed (the patient walking on alone), the first armed tick's σ is the global
    projection of the foot where it is then; the σ tracked before the disarm is by then far from it."""
    loop = fast_loop(patient=PatientModel(effort=1.0))
    loop.run_for(2.0)
    assert loop.supervisor.armed
    loop.submit(C.Disarm())
    loop.run_for(1.5)
    path, stale = loop.controller.path, loop.controller.s
    assert stale is not None
    q = loop.plant.read().q
    projected = path.project(foot_position(path.l1, path.l2, q)).s
    gap = abs((stale - projected + 0.5 * path.length) % path.length - 0.5 * path.length)
    assert gap > 0.05, f"the stale σ is {gap * 100:.1f} cm from the projection: no test of the re-seed"
    arm = loop.submit(C.Arm())
    loop.step()
    assert arm.result(0).accepted
    row = loop.latest()
    np.testing.assert_array_equal(row.q, q)  # ideal encoders: the q the law saw
    assert row.s == pytest.approx(projected, abs=1e-12)
    assert loop.controller.s == pytest.approx(projected, abs=1e-12)
