"""The tick's torque (``safety.supervised_law``): the law through the supervisor, or zero torque checked."""

from __future__ import annotations

import numpy as np
import pytest

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.law import ControlSettings, control_law
from exoffc_core.jit import signature_of
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.kinematics import inverse_kinematics
from exoffc_core.plant import PlantState
from exoffc_core.safety import supervised_law
from exoffc_core.safety.supervise import Fault, SafetyLimits, supervise
from exoffc_core.safety.supervised_law import supervised_torque
from exoffc_core.safety.supervised_step_kernel import supervised_step
from exoffc_core.safety.supervisor import LoopSupervisor

T = 0.001


L1, L2 = 0.42, 0.43


@pytest.fixture(scope="module")
def path() -> GaitPath:
    return GaitPath.normative(l1=L1, l2=L2)


def parts(path: GaitPath) -> tuple[AdaptiveFFC, LoopSupervisor]:
    ctrl = AdaptiveFFC(path)
    sup = LoopSupervisor(SafetyLimits(), T, armed_at=-1.0)  # armed, the arming ramp done
    return ctrl, sup


def on_path(path: GaitPath, offset=(0.0, 0.0), **kw) -> PlantState:
    """A state with the foot at the path's start plus ``offset`` [m]."""
    p = np.asarray(path.point(0.0)) + np.asarray(offset)
    q = inverse_kinematics(L1, L2, p)
    return PlantState(0.0, np.asarray(q, dtype=float), np.zeros(2), **kw)


def test_armed_the_law_runs_and_its_torque_passes_the_supervisor(path):
    ctrl, sup = parts(path)
    verdict, out = supervised_torque(ctrl, sup, on_path(path, (0.0, 0.02)), np.zeros(2), T, 0.0, 0.0, run_law=True)
    assert out is not None and out is ctrl.last
    assert np.any(verdict.tau != 0.0)
    # From zero torque the first tick moves at most rate · T per joint: the law's torque, rate-limited.
    step = np.asarray(SafetyLimits().torque_rate_limit) * T
    np.testing.assert_allclose(verdict.tau, np.clip(out.tau, -step, step), rtol=1e-12)


def test_paused_disarmed_or_non_finite_the_law_holds_and_zero_torque_is_checked(path):
    for case in ("paused", "disarmed", "nan"):
        ctrl, sup = parts(path)
        state = on_path(path, (0.0, 0.02))
        qd = np.zeros(2)
        if case == "disarmed":
            sup.disarm()
        if case == "nan":
            qd = np.array([np.nan, 0.0])
        verdict, out = supervised_torque(ctrl, sup, state, qd, T, 0.0, 0.0, run_law=case != "paused")
        assert out is None and ctrl.last is None, case
        np.testing.assert_array_equal(verdict.tau, np.zeros(2))
        if case == "nan":
            assert Fault.NONFINITE_STATE in Fault(int(verdict.faults))


def test_the_device_stop_bit_latches_only_while_armed(path):
    """Armed, a device stop zeroes the torque and latches; disarmed it is left to block Arm."""
    ctrl, sup = parts(path)
    verdict, _ = supervised_torque(ctrl, sup, on_path(path, device_stop=True), np.zeros(2), T, 0.0, 0.0, run_law=True)
    assert Fault.DEVICE_STOP in Fault(int(verdict.latched)) and np.all(verdict.tau == 0.0)
    ctrl, sup = parts(path)
    sup.disarm()
    verdict, _ = supervised_torque(ctrl, sup, on_path(path, device_stop=True), np.zeros(2), T, 0.0, 0.0, run_law=True)
    assert int(verdict.latched) == 0


def test_a_stale_state_trips_the_watchdog_whether_the_law_runs_or_not(path):
    for run_law in (True, False):
        ctrl, sup = parts(path)
        verdict, _ = supervised_torque(ctrl, sup, on_path(path), np.zeros(2), T, 1.0, 0.0, run_law=run_law)
        assert Fault.WATCHDOG in Fault(int(verdict.latched)) and np.all(verdict.tau == 0.0)


def test_the_compiled_step_is_the_law_then_the_supervisor_then_the_euler_step(path):
    """The one compiled call (``supervised_step_kernel``) against its parts called one by one from Python: the
    law (``control_law``), the supervisor (``supervise``) on its command, then â + T â̇ clipped to the box where
    the verdict allows adaptation. 300 ticks of a leg moving at randomly wandering rates under a torque limit and the
    default rate limit (both engage: adaptation holds on those ticks), bit for bit."""
    rng = np.random.default_rng(12)
    limits = SafetyLimits(torque_limit=(100.0, 50.0))
    ctrl = AdaptiveFFC(path)
    sup = LoopSupervisor(limits, T, armed_at=-1.0)
    a_ref, s_ref, state_ref = ctrl.a_hat, None, sup.state
    box = ctrl.gains.adaptation
    held = moved = 0
    q, qd = np.asarray(on_path(path).q), np.zeros(2)
    for k in range(300):
        t = k * T
        qd = qd + rng.normal(0.0, 0.05, 2)
        q = q + T * qd
        verdict, out = supervised_torque(ctrl, sup, PlantState(t, q.copy(), np.zeros(2)), qd, T, t, t, True)
        ref_out = control_law(q, qd, s_ref, a_ref, ControlSettings(path, ctrl.gains))
        ref = supervise(q, qd, ref_out.tau, t, t, state_ref, limits, T)
        if ref.adapt_allowed:
            stepped = np.clip(a_ref + T * ref_out.a_hat_dot, box.lower_bound, box.upper_bound)
            moved += bool(np.any(stepped != a_ref))
            a_ref = stepped
        else:
            held += 1
        s_ref, state_ref = ref_out.projection.s, ref.state
        assert out is not None
        np.testing.assert_array_equal(out.tau, ref_out.tau, err_msg=f"tick {k}")
        np.testing.assert_array_equal(out.a_hat_dot, ref_out.a_hat_dot, err_msg=f"tick {k}")
        np.testing.assert_array_equal(verdict.tau, ref.tau, err_msg=f"tick {k}")
        assert (int(verdict.faults), int(verdict.latched)) == (int(ref.faults), int(ref.latched)), f"tick {k}"
        np.testing.assert_array_equal(ctrl.a_hat, a_ref, err_msg=f"tick {k}")
        assert ctrl.s == s_ref
    assert 10 < held < 290 and moved > 10, (held, moved)


def test_every_kind_of_tick_passes_the_one_signature_the_compiled_entry_takes(path, monkeypatch):
    """The step is called through its compiled entry for one signature (``jit.entry_point``), which unboxes its
    arguments unchecked: every kind of tick must build arguments of exactly those types."""
    seen = set()
    real = supervised_law._step

    def spy(args):
        seen.add(signature_of(args))
        return real(args)

    monkeypatch.setattr(supervised_law, "_step", spy)
    ctrl, sup = parts(path)
    state, qd = on_path(path, (0.0, 0.01)), np.zeros(2)
    nan = np.array([np.nan, 0.0])
    theta = np.linspace(0.1, 0.8, 8)
    acts = [
        ("law", lambda: None), ("paused", lambda: None), ("nan", lambda: None),
        ("known", lambda: ctrl.set_mode("known", theta)), ("field only", lambda: ctrl.set_mode("field_only")),
        ("none", lambda: ctrl.set_mode("none")), ("adaptive", lambda: ctrl.set_mode("adaptive")),
        ("ramp of n", lambda: ctrl.ramp_gains(ctrl.gains.replace(normal_exponent=3, normal_scale=0.01), 0.5)),
        ("levels", lambda: (ctrl.ramp_assistance(0.5, 0.5), ctrl.ramp_compensation(0.0, 0.5))),
        ("frozen", ctrl.freeze), ("stop", sup.request_stop), ("disarmed", sup.disarm),
    ]  # fmt: skip
    for k, (name, act) in enumerate(acts):
        act()
        for _ in range(3):
            supervised_torque(ctrl, sup, state, nan if name == "nan" else qd, T, k * T, k * T, name != "paused")
    assert len(seen) == 1, seen
    assert next(iter(seen)) in supervised_step.overloads
