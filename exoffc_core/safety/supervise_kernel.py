"""The per-leg arithmetic of ``supervise``, compiled: checks 1–7 of its docstring, one leg at a time
(``supervise_leg``; ``supervise_legs`` runs it over legs, and the supervised law step calls it for its leg).

``supervise`` stays the one supervisor (validation, the verdict, the fault events around this
core); this is its inner loop over legs, so one leg and a batch run the same compiled code. The
fault bits are passed in (``bits``, in the order of ``BITS``), never read as globals: numba's
cache would keep a global's old value after an edit of another file.

Besides the verdict, each joint gets ``joint`` bits: the per-joint faults (the ``Fault`` values of
NONFINITE_STATE, NONFINITE_COMMAND, ROM_PAST, VELOCITY, ROM_NEAR, TORQUE_LIMIT, RATE_LIMIT) and
four details the fault log reports (``BAD_Q``: q itself is not finite; ``BAD_TAU``: the torque the
actuator reports is not; ``PAST_LOW``: past q_min rather than q_max; ``BAND_LOW``: in the band by
q_min). A measured torque that is not finite is a sensor fault (NONFINITE_STATE), as a non-finite
angle or rate is. NaN compares False, so every "ok" test
fails closed, as in ``supervise``.
"""

from __future__ import annotations

import math

from exoffc_core.jit import njit

BITS = ("NONFINITE_STATE", "NONFINITE_COMMAND", "TORQUE_LIMIT", "RATE_LIMIT", "ROM_NEAR", "ROM_PAST", "VELOCITY",
        "WATCHDOG", "STOP", "DEVICE_STOP", "DEVICE_FAULT", "STALE", "IMPLAUSIBLE_STATE")  # fmt: skip
"""The ``Fault`` members whose values ``bits`` holds, in this order."""
BAD_Q, PAST_LOW, BAND_LOW, BAD_TAU = 1 << 40, 1 << 41, 1 << 42, 1 << 43
"""Details in the per-joint bits (above every ``Fault`` bit)."""
MEASURED_TORQUE_FACTOR = 2.0
"""A finite measured torque above this many times the joint's torque limit is no working sensor's reading (the
drive applies at most the limit the host commands): IMPLAUSIBLE_STATE, latched."""
ARMED, ARM_TIME, LATCHED, LAST_FAULTS, LAST_TAU0, LAST_TAU1, RAMP = range(7)
"""One leg's supervisor state between ticks as floats (``LoopSupervisor.values``): armed (1.0 / 0.0), the arm
time [s], the latched faults and the last tick's faults (``Fault`` bits, exact in a float), the torque sent
last tick [N·m] and the arming ramp it was sent with."""
LEG_STATE = 7


@njit
def keep_leg(values, v):
    """Keep one leg's verdict ``v`` (``supervise_leg``'s tuple) as its new state in ``values`` (``LEG_STATE``);
    returns the faults that rose this tick (``Fault`` bits neither latched nor present the tick before)."""
    risen = v[2] & ~(int(values[LAST_FAULTS]) | int(values[LATCHED]))
    values[ARMED] = 1.0 if v[7] else 0.0
    values[LATCHED], values[LAST_FAULTS] = v[3], v[2]
    values[LAST_TAU0], values[LAST_TAU1], values[RAMP] = v[0], v[1], v[6]
    return risen


@njit
def supervise_leg(q0, q1, w0, w1, c0, c1, m0, m1, t, t_valid, armed_in, arm_time, latched_in, last0, last1, stop,
                  device_stop, device_fault, q_min, q_max, velocity, band_lo, band_hi, tau_limit, rate, timeout,
                  lost_after, period, ramp_s, bits, joint_out, target_out):  # fmt: skip
    """One leg (angles q, rates w, command c, measured torque m per joint): ``supervise``'s steps 1–7.

    Writes the per-joint bits into ``joint_out`` (2,) and the torque before the rate limit into
    ``target_out`` (2,); returns (τ0, τ1, faults, latched, saturated, adapt allowed, ramp, armed, age).
    """
    nonfinite_state, nonfinite_command, torque_limit, rate_limit = bits[0], bits[1], bits[2], bits[3]
    rom_near, rom_past, too_fast, watchdog = bits[4], bits[5], bits[6], bits[7]
    stop_bit, device_stop_bit, device_fault_bit, stale_bit, implausible = bits[8], bits[9], bits[10], bits[11], bits[12]
    # 1. Faults that latch whatever the arming.
    first = 0
    for j in range(2):
        qj, wj, cj, mj = (q0, w0, c0, m0) if j == 0 else (q1, w1, c1, m1)
        jb = 0
        if not math.isfinite(qj):
            jb |= nonfinite_state | BAD_Q
        if not math.isfinite(wj):
            jb |= nonfinite_state
        if not math.isfinite(mj):
            jb |= nonfinite_state | BAD_TAU
        elif abs(mj) > MEASURED_TORQUE_FACTOR * tau_limit[j]:
            jb |= implausible
        if not math.isfinite(cj):
            jb |= nonfinite_command
        joint_out[j] = jb
        first |= jb & (nonfinite_state | nonfinite_command | implausible)
    age = t - t_valid if (math.isfinite(t) and math.isfinite(t_valid)) else math.nan
    stale = 0
    if not (age <= max(timeout, lost_after)):
        first |= watchdog
    elif not (age <= timeout):
        stale = stale_bit  # late, not lost (yet): zero torque, nothing latched
    if stop:
        first |= stop_bit
    if device_stop:
        first |= device_stop_bit
    if device_fault:
        first |= device_fault_bit
    # 2. Disarmed or latched: zero.
    armed = armed_in and ((latched_in | first) == 0)
    # 3. Protective stops.
    second = 0
    for j in range(2):
        qj, wj = (q0, w0) if j == 0 else (q1, w1)
        past_lo, past_hi = qj < q_min[j], qj > q_max[j]
        if (past_lo or past_hi) and armed:
            joint_out[j] |= rom_past | (PAST_LOW if past_lo else 0)
            second |= rom_past
        if abs(wj) > velocity[j] and armed:
            joint_out[j] |= too_fast
            second |= too_fast
    latched = latched_in | first | second
    armed = armed and second == 0
    # 4–7. Limits on the torque of an active leg: armed, with a state that is not late.
    active = armed and stale == 0
    ramp = min(max((t - arm_time) / ramp_s, 0.0), 1.0)
    reported = stale if armed else 0
    tau0 = tau1 = 0.0
    for j in range(2):
        qj, c, last = (q0, c0, last0) if j == 0 else (q1, c1, last1)
        lim = tau_limit[j]
        in_lo, in_hi = qj < band_lo[j], qj > band_hi[j]
        out_cmd = (in_lo and c < 0.0) or (in_hi and c > 0.0)
        x = 0.0 if out_cmd else c
        over = abs(x) > lim
        x = min(max(x, -lim), lim)
        target = x * ramp
        target_out[j] = target
        step = rate[j] * period
        y = min(max(target, last - step), last + step)
        over_after = abs(y) > lim
        rate_hit = y != target
        y = min(max(y, -lim), lim)
        out_after = (in_lo and y < 0.0) or (in_hi and y > 0.0)
        rate_hit = rate_hit and not (over_after or out_after) and active
        sent = 0.0 if (out_after or not active) else y
        if j == 0:
            tau0 = sent
        else:
            tau1 = sent
        jb = BAND_LOW if in_lo else 0
        if (out_cmd or out_after) and active:
            jb |= rom_near
        if (over or over_after) and active:
            jb |= torque_limit
        if rate_hit:
            jb |= rate_limit
        joint_out[j] |= jb
        reported |= jb & (rom_near | torque_limit | rate_limit)
    faults = first | second | reported
    return (tau0, tau1, faults, latched, reported != 0, active and reported == 0 and ramp >= 1.0,
            ramp if active else 0.0, armed, age)  # fmt: skip


@njit
def supervise_legs(q, qd, tau_cmd, tau_measured, t, t_valid, armed_in, arm_time, latched_in, last_tau, stop,
                   device_stop, device_fault, q_min, q_max, velocity, band_lo, band_hi, tau_limit, rate, timeout,
                   lost_after, period, ramp_s, bits, tau_out, faults_out, latched_out, saturated_out, adapt_out,
                   ramp_out, armed_out, joint_out, target_out, age_out):  # fmt: skip
    """Legs i of (M, 2) / (M,) arrays: ``supervise_leg`` for each."""
    for i in range(q.shape[0]):
        r = supervise_leg(q[i, 0], q[i, 1], qd[i, 0], qd[i, 1], tau_cmd[i, 0], tau_cmd[i, 1], tau_measured[i, 0],
                          tau_measured[i, 1], t[i], t_valid[i],
                          armed_in[i], arm_time[i], latched_in[i], last_tau[i, 0], last_tau[i, 1], stop[i],
                          device_stop[i], device_fault[i], q_min, q_max, velocity, band_lo, band_hi, tau_limit, rate,
                          timeout, lost_after, period, ramp_s, bits, joint_out[i], target_out[i])  # fmt: skip
        tau_out[i, 0], tau_out[i, 1], faults_out[i], latched_out[i] = r[0], r[1], r[2], r[3]
        saturated_out[i], adapt_out[i], ramp_out[i], armed_out[i], age_out[i] = r[4], r[5], r[6], r[7], r[8]
