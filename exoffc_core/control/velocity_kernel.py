"""q̇ from encoder angles, compiled: the one implementation of the estimator's step, per leg.

``VelocityEstimator`` (one leg), ``runtime.joint_velocity.JointVelocity`` (the loop's q̇), the loop's
compiled tick and the batched loop (a loop over legs) call these functions; nothing else computes q̇.

State of one leg, ``RATE_STATE`` floats: the last angles (q1, q2) [rad], the estimate (q̇1, q̇2)
[rad/s], whether a last angle is held (1.0 / 0.0), whether the last reading was not finite.
Step (``velocity`` module): q̇ ← q̇ + α ((q − q_last) / T − q̇), the hip difference wrapped to (−π, π].
"""

from __future__ import annotations

import math

from exoffc_core.jit import njit

RATE_STATE = 6
"""Floats of one leg's estimator state: q1, q2, q̇1, q̇2, has a last q, last q not finite."""


@njit
def wrap_angle(e):
    """``math.remainder(e, 2π)``: e itself for |e| ≤ π (every sample of a moving leg), else folded into (−π, π]."""
    return e if abs(e) <= math.pi else e - 2 * math.pi * round(e / (2 * math.pi))


@njit
def estimate_rate(state, q0, q1, period, alpha):
    """Feed angles (q0, q1) [rad] to the estimator ``state`` (``RATE_STATE``, in place); returns (q̇1, q̇2) [rad/s].
    The first sample after a reset only records q (the estimate stays as it was: zero)."""
    if state[4] != 0.0:
        raw0, raw1 = wrap_angle(q0 - state[0]) / period, (q1 - state[1]) / period
        state[2], state[3] = state[2] + alpha * (raw0 - state[2]), state[3] + alpha * (raw1 - state[3])
    state[0], state[1], state[4] = q0, q1, 1.0
    return state[2], state[3]


@njit
def reset_rate(state, q0, q1, have_q):
    """Forget the past: at rest, from (q0, q1) [rad] when ``have_q`` (else the next sample starts it)."""
    state[0], state[1], state[2], state[3] = q0, q1, 0.0, 0.0
    state[4] = 1.0 if have_q else 0.0
    state[5] = 0.0


@njit
def joint_rate(state, q0, q1, device, dq0, dq1, period, alpha):
    """The tick's q̇ (``JointVelocity``): the device's (dq0, dq1) when ``device``; else estimated from q, which
    restarts at rest when q comes back after non-finite readings; NaN while q is not finite."""
    finite = math.isfinite(q0) and math.isfinite(q1)
    if device:
        r0, r1 = dq0, dq1
    elif finite:
        if state[5] != 0.0:
            reset_rate(state, q0, q1, True)
        r0, r1 = estimate_rate(state, q0, q1, period, alpha)
    else:
        r0, r1 = math.nan, math.nan
    state[5] = 0.0 if finite else 1.0
    return r0, r1
