"""The per-leg arithmetic of ``supervise``, compiled: checks 1–7 of its docstring, one leg at a time.

``supervise`` stays the one supervisor (validation, the verdict, the fault events around this
core); this is its inner loop over legs, so one leg and a batch run the same compiled code. The
fault bits are passed in (``bits``, in the order of ``BITS``), never read as globals: numba's
cache would keep a global's old value after an edit of another file.

Besides the verdict, each joint gets ``joint`` bits: the per-joint faults (the ``Fault`` values of
NONFINITE_STATE, NONFINITE_COMMAND, ROM_PAST, VELOCITY, ROM_NEAR, TORQUE_LIMIT, RATE_LIMIT) and
three details the fault log reports (``BAD_Q``: q itself is not finite; ``PAST_LOW``: past q_min
rather than q_max; ``BAND_LOW``: in the band by q_min). NaN compares False, so every "ok" test
fails closed, as in ``supervise``.
"""

from __future__ import annotations

import math

from exoffc_core.jit import njit

BITS = ("NONFINITE_STATE", "NONFINITE_COMMAND", "TORQUE_LIMIT", "RATE_LIMIT", "ROM_NEAR", "ROM_PAST", "VELOCITY",
        "WATCHDOG", "STOP", "DEVICE_STOP", "DEVICE_FAULT")  # fmt: skip
"""The ``Fault`` members whose values ``bits`` holds, in this order."""
BAD_Q, PAST_LOW, BAND_LOW = 1 << 40, 1 << 41, 1 << 42
"""Details in the per-joint bits (above every ``Fault`` bit)."""


@njit
def supervise_legs(q, qd, tau_cmd, t, t_valid, armed_in, arm_time, latched_in, last_tau, stop, device_stop,
                   device_fault, q_min, q_max, velocity, band_lo, band_hi, tau_limit, rate, timeout, period, ramp_s,
                   bits, tau_out, faults_out, latched_out, saturated_out, adapt_out, ramp_out, armed_out, joint_out,
                   target_out, age_out):  # fmt: skip
    """Legs i of (M, 2) / (M,) arrays: the torque to send and the faults (``supervise``'s steps 1–7)."""
    nonfinite_state, nonfinite_command, torque_limit, rate_limit = bits[0], bits[1], bits[2], bits[3]
    rom_near, rom_past, too_fast, watchdog = bits[4], bits[5], bits[6], bits[7]
    stop_bit, device_stop_bit, device_fault_bit = bits[8], bits[9], bits[10]
    for i in range(q.shape[0]):
        # 1. Faults that latch whatever the arming.
        first = 0
        for j in range(2):
            jb = 0
            if not math.isfinite(q[i, j]):
                jb |= nonfinite_state | BAD_Q
            if not math.isfinite(qd[i, j]):
                jb |= nonfinite_state
            if not math.isfinite(tau_cmd[i, j]):
                jb |= nonfinite_command
            joint_out[i, j] = jb
            first |= jb & (nonfinite_state | nonfinite_command)
        age = t[i] - t_valid[i] if (math.isfinite(t[i]) and math.isfinite(t_valid[i])) else math.nan
        age_out[i] = age
        if not (age <= timeout):
            first |= watchdog
        if stop[i]:
            first |= stop_bit
        if device_stop[i]:
            first |= device_stop_bit
        if device_fault[i]:
            first |= device_fault_bit
        # 2. Disarmed or latched: zero.
        armed = armed_in[i] and ((latched_in[i] | first) == 0)
        # 3. Protective stops.
        second = 0
        for j in range(2):
            past_lo, past_hi = q[i, j] < q_min[j], q[i, j] > q_max[j]
            if (past_lo or past_hi) and armed:
                joint_out[i, j] |= rom_past | (PAST_LOW if past_lo else 0)
                second |= rom_past
            if abs(qd[i, j]) > velocity[j] and armed:
                joint_out[i, j] |= too_fast
                second |= too_fast
        latched = latched_in[i] | first | second
        armed = armed and second == 0
        # 4–7. Limits on the torque of an active leg.
        ramp = min(max((t[i] - arm_time[i]) / ramp_s, 0.0), 1.0)
        reported = 0
        for j in range(2):
            lim, c, last = tau_limit[j], tau_cmd[i, j], last_tau[i, j]
            in_lo, in_hi = q[i, j] < band_lo[j], q[i, j] > band_hi[j]
            out_cmd = (in_lo and c < 0.0) or (in_hi and c > 0.0)
            x = 0.0 if out_cmd else c
            over = abs(x) > lim
            x = min(max(x, -lim), lim)
            target = x * ramp
            target_out[i, j] = target
            step = rate[j] * period
            y = min(max(target, last - step), last + step)
            over_after = abs(y) > lim
            rate_hit = y != target
            y = min(max(y, -lim), lim)
            out_after = (in_lo and y < 0.0) or (in_hi and y > 0.0)
            rate_hit = rate_hit and not (over_after or out_after) and armed
            tau_out[i, j] = 0.0 if (out_after or not armed) else y
            jb = BAND_LOW if in_lo else 0
            if (out_cmd or out_after) and armed:
                jb |= rom_near
            if (over or over_after) and armed:
                jb |= torque_limit
            if rate_hit:
                jb |= rate_limit
            joint_out[i, j] |= jb
            reported |= jb & (rom_near | torque_limit | rate_limit)
        faults_out[i] = first | second | reported
        latched_out[i] = latched
        saturated_out[i] = reported != 0
        ramp_out[i] = ramp if armed else 0.0
        adapt_out[i] = armed and reported == 0 and ramp >= 1.0
        armed_out[i] = armed
