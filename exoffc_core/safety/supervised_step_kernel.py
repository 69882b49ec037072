"""One leg's supervised law step, compiled: the control law, the safety supervisor on its command, then
the estimate's Euler step, in one call (the tick's arithmetic between the sensors and the actuators).

``supervised_step`` is the one implementation of that sequence: the single-leg loops call it for their
leg (``safety.supervised_law``) and the batched loop for each of its legs (``batch.kernels``):

1. the state is judged before anything computes with it: the law runs only if ``run_law`` (armed, not
   paused) and the state is one the supervisor lets torque through, finite and inside the range of motion
   and the velocity limit (``admits_law``; outside, the supervisor latches ROM_PAST, VELOCITY or
   NONFINITE_STATE this tick whatever the command). Then ``control.law_kernel.leg_law`` gives τ_cmd, â̇
   and the task-space quantities; else τ_cmd = 0 and the law is not evaluated (its result reads NaN);
2. ``supervise_kernel.supervise_leg`` judges τ_cmd (steps 1–7 of ``safety.supervise``), armed or not;
3. where the law ran and the supervisor allows adaptation (nothing limited, the arming ramp done),
   â ← â + T â̇, clipped to the gain set's box (explicit Euler, Eq. 33; the box as a projection by
   clipping), in place in ``a_hat``.

The law reads ``a_law`` (â itself, or in mode "known" the true a, which never adapts) before step 3
writes ``a_hat``; they may be the same array.
"""

from __future__ import annotations

import math

from exoffc_core.control.law_kernel import LawResult, euler_step, leg_law
from exoffc_core.jit import njit
from exoffc_core.safety.supervise_kernel import supervise_leg

_NAN = math.nan
EVENT_IN = 11
"""Floats of an ``event_in`` array (``keep_event_inputs``): q1, q2, q̇1, q̇2, τ_cmd 1, 2, the torque sent the tick
before 1, 2, the state's age [s], measured τ 1, 2."""


@njit
def keep_event_inputs(event_in, q1, q2, w1, w2, c1, c2, last1, last2, age, m1, m2):
    """What a tick's fault events are built from (``supervised_law.step_events``), into ``event_in`` (``EVENT_IN``),
    so a compiled loop returns to Python only on a tick where a fault rose."""
    event_in[0], event_in[1], event_in[2], event_in[3] = q1, q2, w1, w2
    event_in[4], event_in[5], event_in[6], event_in[7], event_in[8] = c1, c2, last1, last2, age
    event_in[9], event_in[10] = m1, m2


@njit
def admits_law(q1, q2, w1, w2, q_min, q_max, velocity):
    """Whether the law may compute with this state: every number finite, q inside [q_min, q_max] and |q̇| within the
    velocity limit per joint (NaN compares False: fails closed)."""
    return (q_min[0] <= q1 <= q_max[0] and q_min[1] <= q2 <= q_max[1] and abs(w1) <= velocity[0]
            and abs(w2) <= velocity[1])  # fmt: skip


@njit
def supervised_step(q1, q2, w1, w2, m1, m2, run_law, l1, l2, a_law, a_hat, s0, track, table, field, adaptation,
                    switches, blend_from, dt, t, t_valid, armed_in, arm_time, latched_in, last0, last1, stop,
                    device_stop, device_fault, q_min, q_max, velocity, band_lo, band_hi, tau_limit, rate, timeout,
                    lost_after, ramp_s, bits, W, Y, a_dot, joint_out, target_out):  # fmt: skip
    """The law, the supervisor and â's step for one leg (module docstring).

    Args:
        q1, q2, w1, w2: Joint angles [rad] and rates [rad/s] as measured.
        m1, m2: The torques the actuators report [N·m] (the supervisor judges them finite).
        run_law: Evaluate the law (else the supervisor judges zero torque).
        l1 … blend_from: ``leg_law``'s arguments (``a_law`` is its ``a_hat``).
        a_hat: (8,) in/out: the estimate, stepped in place where adaptation is allowed.
        dt: Tick period T [s] (the supervisor's period too).
        t … bits: ``supervise_leg``'s arguments (the supervisor's state, limits and bits).
        W, Y, a_dot: (2, 8), (2, 8), (8,) out: the law's regressors and â̇ (untouched without the law).
        joint_out, target_out: (2,) out: the supervisor's per-joint bits and its torque before the rate limit.

    Returns:
        (``LawResult`` (NaN when the law did not run), the supervisor's tuple: τ0, τ1, faults, latched,
        saturated, adapt allowed, ramp, armed, age; whether the law ran).
    """
    law = run_law and admits_law(q1, q2, w1, w2, q_min, q_max, velocity)
    if law:
        r = leg_law(q1, q2, w1, w2, l1, l2, a_law, s0, track, table, field, adaptation, switches, blend_from, W, Y,
                    a_dot)  # fmt: skip
        c0, c1 = r.tau_hip, r.tau_knee
    else:
        n = _NAN
        r = LawResult(n, n, n, n, n, n, n, n, n, n, n, n, n, n, n, n, n, n, n, n, n, n, n)
        c0 = c1 = 0.0
    v = supervise_leg(q1, q2, w1, w2, c0, c1, m1, m2, t, t_valid, armed_in, arm_time, latched_in, last0, last1, stop,
                      device_stop, device_fault, q_min, q_max, velocity, band_lo, band_hi, tau_limit, rate, timeout,
                      lost_after, dt, ramp_s, bits, joint_out, target_out)  # fmt: skip
    if law and v[5]:
        euler_step(a_hat, a_dot, dt, adaptation)
    return r, v, law
