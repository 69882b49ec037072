"""Ramps of gains and levels (``ramp``), through the controller and the loop, and STOP / Arm."""

from __future__ import annotations

import numpy as np
import pytest

from exoffc_core.control.force_field import force_field
from exoffc_core.control.gains import FieldGains
from exoffc_core.control.ramp import CONTINUOUS_GAINS, GainRamp, LevelRamp, interpolate_gains
from exoffc_core.errors import InvalidParameter
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import FLAG_DISARMED, FLAG_FAULT, FLAG_RAMPING, FLAG_STOP, column

A = FieldGains()
B = FieldGains().replace(tunnel_half_width=0.02, tangential_push=30.0, normal_damping=100.0, normal_scale=0.0005)


@pytest.mark.parametrize("alpha", [0.0, 0.25, 0.5, 1.0])
def test_interpolated_gains_lie_between_their_ends(alpha: float) -> None:
    g = interpolate_gains(A, B, alpha)
    for k in CONTINUOUS_GAINS:
        lo, hi = sorted((getattr(A, k), getattr(B, k)))
        assert lo <= getattr(g, k) <= hi
        assert getattr(g, k) == pytest.approx((1 - alpha) * getattr(A, k) + alpha * getattr(B, k))
    assert g.normal_exponent == B.normal_exponent and g.adaptation == B.adaptation


def test_retarget_mid_ramp_starts_from_the_gains_in_force() -> None:
    ramp = GainRamp(A, B, 1.0)
    ramp.advance(0.3)
    now = ramp.effective()
    again = ramp.retarget(A)
    assert again.effective() == now, "no jump when the target changes mid-ramp"
    assert again.elapsed == 0.0 and again.target == A


def test_an_exponent_change_blends_forces_and_refuses_a_second_change() -> None:
    cubic = A.replace(normal_exponent=3, normal_scale=0.003)
    ramp = GainRamp(A, cubic, 1.0)
    assert ramp.blends_forces
    ramp.advance(0.5)
    with pytest.raises(InvalidParameter, match="n is still ramping"):
        ramp.retarget(A)
    ramp.advance(0.5)
    assert ramp.done and ramp.retarget(A).target == A


def test_level_ramp_takes_at_least_its_minimum_time() -> None:
    r = LevelRamp(1.0, 1.0)
    r.set(0.9)
    steps = 0
    while r.ramping:
        r.advance(0.001)
        steps += 1
    assert r.value == 0.9 and steps == pytest.approx(1000, abs=1)
    r.set(0.0)  # a larger change, 0.9 → 0: still 1 s per full scale at most, so 0.9 s → clamped to ≥ 1 s
    steps = 0
    while r.ramping:
        r.advance(0.001)
        steps += 1
    assert steps == pytest.approx(1000, abs=1)


def _field_from_rows(h: np.ndarray, g: FieldGains) -> np.ndarray:
    d, v = column(h, "d"), column(h, "v_m")
    return np.array([force_field(d[i], v[i], g) for i in range(len(d))])


def test_a_tunnel_change_while_walking_reaches_the_field_over_one_second() -> None:
    """The field force sent follows the interpolated set each tick, and no tick jumps as an instant change would."""
    loop = build_loop(LoopConfig(history_seconds=5.0), clock=FakeClock())
    loop.run_for(3.0)
    k = loop.tick_count
    loop.submit(C.SetGains(B))
    loop.run_for(1.5)
    h = loop.history(1.5)
    ticks = column(h, "tick")
    width = column(h, "tunnel_half_width")
    during = (ticks >= k) & (ticks < k + 999)
    assert np.all(np.diff(width[during]) < 0.0), "D_t in force shrinks monotonically"
    assert width[during][0] < A.tunnel_half_width and np.all(width[ticks >= k + 999] == B.tunnel_half_width)
    assert np.all(column(h, "flags")[during].astype(int) & FLAG_RAMPING)
    # Each tick's field equals the field of the interpolated set at that tick (assistance 1).
    alpha = (ticks - k + 1) / 1000.0
    F = column(h, "F_total")
    for i in np.flatnonzero(during)[::50]:
        g = interpolate_gains(A, B, alpha[i])
        np.testing.assert_allclose(F[i], force_field(column(h, "d")[i], column(h, "v_m")[i], g), atol=1e-9)


def test_stop_latches_until_reset_and_arm_then_torque_ramps_in() -> None:
    loop = build_loop(LoopConfig(history_seconds=5.0), clock=FakeClock())
    loop.run_for(1.0)
    assert np.any(loop.latest().tau != 0.0)
    stop = loop.submit(C.Stop(sender="viewer-2"))
    loop.step()
    assert stop.result(0).accepted
    t = loop.latest()
    assert np.all(t.tau == 0.0) and t.flag(FLAG_STOP) and t.flag(FLAG_FAULT) and t.flag(FLAG_DISARMED)
    assert loop.status().fault == "STOP pressed by viewer-2"
    # Arm is refused while STOP holds; nothing restarts by itself.
    arm = loop.submit(C.Arm())
    loop.run_for(0.5)
    assert not arm.result(0).accepted and "reset it first" in arm.result(0).reason
    assert np.all(column(loop.history(0.5), "tau") == 0.0)
    loop.submit(C.ResetFault(sender="operator"))
    loop.run_for(0.2)
    t = loop.latest()
    assert not t.flag(FLAG_STOP) and t.flag(FLAG_DISARMED) and np.all(t.tau == 0.0)
    a_before = loop.controller.a_hat
    loop.submit(C.Arm(sender="operator"))
    loop.run_for(1.0)
    h = loop.history(1.0)
    scale = column(h, "arm_scale")
    ramp = scale[(scale > 0.0) & (scale < 1.0)]
    assert np.all(np.diff(ramp) > 0.0) and len(ramp) == pytest.approx(500, abs=2), "0.5 s arming ramp"
    tau, tau_cmd = column(h, "tau"), column(h, "tau_cmd")
    # Where no limit engaged, the torque sent is the law's scaled by the ramp; where one did, the
    # supervisor's limits hold (±100 N·m under the ramp, the rate limit between ticks).
    free = column(h, "faults")[:400] == 0
    assert np.count_nonzero(free) > 200
    np.testing.assert_allclose(tau[:400][free], (tau_cmd[:400] * scale[:400, None])[free], atol=1e-12)
    assert np.all(np.abs(tau[:400]) <= 100.0 * scale[:400, None] + 1e-12)
    assert np.all(np.abs(np.diff(tau, axis=0)) <= np.array([10.0, 4.0]) + 1e-9)
    assert np.all(scale[-100:] == 1.0)
    # Adaptation held during the ramp, then runs again.
    a_hat = column(h, "a_hat")
    np.testing.assert_array_equal(a_hat[:450], np.broadcast_to(a_before, a_hat[:450].shape))
    assert np.any(a_hat[-1] != a_before)


def _ramp_run(target: FieldGains) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """3 s of walking, then a 1 s ramp to ``target``: (τ, D_t in force, the ramp's rows) over the last 1.4 s."""
    loop = build_loop(LoopConfig(history_seconds=5.0), clock=FakeClock())
    loop.run_for(3.0)
    assert loop.submit(C.SetGains(target)) is not None
    loop.run_for(1.2)
    h = loop.history(1.4)
    ramping = np.flatnonzero(column(h, "flags").astype(int) & FLAG_RAMPING)
    assert len(ramping) == pytest.approx(1000, abs=2)
    return column(h, "tau"), column(h, "tunnel_half_width"), ramping


SAME_N = A.replace(tangential_push=80.0, tunnel_half_width=0.03, curvature_cap=30.0)
"""A ramp of K_ft, D_t and the cap alone: the smoothness the blended ramps are held to."""


def _ramp_steps(target: FieldGains) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """``_ramp_run``'s torque steps per joint [N·m]: (the ramp's first tick, the largest of the 0.1 s of walking before
    it, the largest during the ramp), D_t in force, the first ramp row."""
    tau, width, ramping = _ramp_run(target)
    first = int(ramping[0])
    walking = np.max(np.abs(np.diff(tau[first - 100 : first], axis=0)), axis=0)
    during = np.max(np.abs(np.diff(tau[first - 1 : ramping[-1] + 1], axis=0)), axis=0)
    return np.abs(tau[first] - tau[first - 1]), walking, during, width, first


def _assert_as_smooth_as_a_plain_ramp(what: str, target: FieldGains) -> tuple[np.ndarray, int]:
    """A blended ramp to ``target``: its first tick moves τ no more than walking does from tick to tick, and no tick of
    it more than 1.25 × those of the plain ramp ``SAME_N``; returns D_t in force and the first ramp row."""
    step, walking, during, width, first = _ramp_steps(target)
    plain = _ramp_steps(SAME_N)[2]
    print(f"\n{what}: first ramp tick |Δτ| {step} N·m (walking before: max {walking} per tick over 0.1 s); "
          f"max per tick during the ramp {during}, a K_ft/D_t/cap ramp {plain} N·m")  # fmt: skip
    assert np.all(step <= 1.5 * walking + 1e-3), (step, walking)
    assert np.all(during <= 1.25 * plain), (during, plain)
    return width, first


def test_an_exponent_change_moves_c_the_tunnel_and_the_curvature_cap_continuously() -> None:
    """n 1 → 3 with c, D_t and the κ cap changing too: what is not blended as a force (c in the reference
    rates and the adaptation error, D_t in force, the cap in the frame's rotation) is interpolated, so the
    first tick of the ramp moves the torque no more than the walking does from tick to tick, and the ramp
    is as smooth as the same change of c, D_t and cap without the change of n."""
    target = A.replace(normal_exponent=3, normal_scale=0.006, tangential_push=80.0, tunnel_half_width=0.03,
                       curvature_cap=30.0)  # fmt: skip
    ramp = GainRamp(A, target, 1.0)
    for alpha in (0.0, 0.3, 1.0):
        ramp.elapsed = alpha
        g = ramp.effective()
        assert g.normal_exponent == 3 and g.normal_scale == target.normal_scale  # the pull: blended as a force
        for k in ("tangential_push", "tunnel_half_width", "curvature_cap"):
            assert getattr(g, k) == pytest.approx((1 - alpha) * getattr(A, k) + alpha * getattr(target, k))
    width, first = _assert_as_smooth_as_a_plain_ramp("n 1 → 3", target)
    assert abs(width[first] - A.tunnel_half_width) < 1e-4, "D_t in force starts where it was"


def test_a_timing_change_blends_the_two_fields_and_target_speeds() -> None:
    """Constant speed → natural timing (no gain set lies between: the forces blend, and the target speed c the law
    uses in the reference rates and the adaptation error blends with them): the first ramp tick moves the torque no
    more than walking does from tick to tick, the ramp no faster than a change of K_ft, D_t and the cap; between
    two natural sets the cadence is interpolated instead."""
    natural = FieldGains.natural()
    ramp = GainRamp(A, natural, 1.0)
    assert ramp.blends_forces and GainRamp(natural, A, 1.0).blends_forces
    slower = natural.replace(cadence=0.3)
    between = GainRamp(natural, slower, 1.0)
    assert not between.blends_forces
    between.elapsed = 0.25
    assert between.effective().cadence == pytest.approx(0.75 * natural.cadence + 0.25 * 0.3)
    _assert_as_smooth_as_a_plain_ramp("constant → natural", natural)
