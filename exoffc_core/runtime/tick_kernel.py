"""One tick of the control loop, compiled: sensors → q̇ → the supervised law step → plant → telemetry row.

``loop_tick`` is the arithmetic of ``ControlLoop.step`` between the commands and the bookkeeping, in one
call (no Python between the parts of a tick); the loop prepares its inputs and reads its outputs:

1. **Sensors.** A simulated plant (``simulate``) is read here: its true angles through the encoder model
   (``leg_kernel.measured_angle``), its held and patient torques; a device's reading comes in ``sensor``
   (t, q1, q2, whether it measured q̇, q̇1, q̇2, the measured τ1, τ2).
2. **q̇**: ``velocity_kernel.joint_rate`` on the loop's estimator state ``rate``.
3. **The supervised law step** (``safety.supervised_step_kernel.supervised_step``): the law where the loop
   wants it (armed, not paused) and the state passes its judgement (finite, in range: ``admits_law``), the
   supervisor on its command, â's step; the supervisor's new state is kept in ``sup``
   (``supervise_kernel.keep_leg``).
4. **Plant.** A simulated plant that is not paused holds the supervisor's torque for one period
   (``leg_kernel.advance_leg``); a device gets it from the loop after this call.
5. **Telemetry**: the tick's row, written into ``ring[slot]`` (``telemetry.FIELDS``); the loop writes the
   tick's compute time into it and then publishes it (the ring's count).

Returns (whether the law ran, the faults that rose this tick, whether â stepped): the loop builds fault events and a
``ControlOutput`` only when someone needs them (``law_out``: the law's ``LawResult`` as floats;
``event_in``: q, q̇, τ_cmd, the torque sent the tick before and the state's age, for the events).
"""

from __future__ import annotations

import math

from exoffc_core.control.velocity_kernel import joint_rate
from exoffc_core.jit import njit
from exoffc_core.model.kinematics_kernel import foot_xy
from exoffc_core.model.path_kernels import gait_phase_at, unwrap_phase
from exoffc_core.runtime.telemetry import FLAG_DISARMED, FLAG_FAULT, FLAG_PUSHING, FLAG_SATURATED, OFFSETS
from exoffc_core.safety.supervise_kernel import LAST_TAU0, LAST_TAU1, keep_leg
from exoffc_core.safety.supervised_step_kernel import keep_event_inputs, supervised_step
from exoffc_core.sim.leg_kernel import advance_leg, measured_angle

_C = {name: sl.start for name, sl in OFFSETS.items()}
T, TICK, Q, QD, FOOT, P_D, T_HAT, N_HAT = (
    _C["t"],
    _C["tick"],
    _C["q"],
    _C["qd"],
    _C["foot"],
    _C["p_d"],
    _C["t_hat"],
    _C["n_hat"],
)
D, S, PHASE, V_M, F_TOTAL, F, TAU, TAU_CMD = (
    _C["d"],
    _C["s"],
    _C["gait_phase"],
    _C["v_m"],
    _C["F_total"],
    _C["F"],
    _C["tau"],
    _C["tau_cmd"],
)
TAU_PATIENT, A_HAT, A_TRUE, MODE, ASSISTANCE = (
    _C["tau_patient"],
    _C["a_hat"],
    _C["a_true"],
    _C["mode"],
    _C["assistance"],
)
TUNNEL, FLAGS, PERIOD, PERIOD_ERROR, OVERRUNS = (
    _C["tunnel_half_width"],
    _C["flags"],
    _C["period"],
    _C["period_error"],
    _C["overruns"],
)
SPEED, COMPENSATION, ARM_SCALE, FAULTS, LATCHED = (
    _C["speed_factor"],
    _C["compensation"],
    _C["arm_scale"],
    _C["faults"],
    _C["latched"],
)
COMPUTE = _C["compute"]
"""Columns of the row (``telemetry.OFFSETS``' starts; ``jit`` stamps the kernels with telemetry.py too)."""
SENSOR = 10
"""Floats of ``sensor``: t [s], q1, q2 [rad], q̇ measured (1.0 / 0.0), q̇1, q̇2 [rad/s], τ1, τ2 measured and a
simulated patient's τ_p1, τ_p2 (0 for a real one) [N·m]."""
ROW_SETTINGS = 8
"""Floats of ``settings``: mode index, assistance, D_t [m], compensation, period [s], period error [s], overruns,
achieved speed factor."""
LAW_OUT = 23
"""Floats of ``law_out``: ``law_kernel.LawResult``'s fields in order."""


@njit
def loop_tick(simulate, advance, law_wanted, sensor, rate, alpha, l1, l2, a_law, a_hat, s0, track, table, field,
              adaptation, switches, blend_from, dt, t_safe, t_valid, sup, stop, device_stop, device_fault, q_min,
              q_max, velocity, band_lo, band_hi, tau_limit, rate_limit, timeout, lost_after, ramp_s, bits, W, Y, a_dot,
              joint, target, law_out, event_in, leg_x, leg_counter, noise0, noise1, patient, theta, leg_l1, leg_l2,
              substeps, end_stops, stop_min, stop_max, sensor_noise, draw0, draw1, resolution, ring, slot, unwrap,
              phase_table, tick, a_true, settings, flags_in, faulted_before):  # fmt: skip
    """One tick (module docstring). ``dt`` is the tick period T [s]; the law's, the supervisor's and the plant's
    arguments are those of ``supervised_step`` and ``advance_leg``; ``flags_in``: the row's flags the loop knows
    before the tick (paused, frozen, stop, ramping); ``faulted_before``: a fault was latched before it."""
    # 1. Sensors.
    if simulate:
        t = leg_counter[0] * dt
        q0 = measured_angle(leg_x[0], draw0, sensor_noise, resolution)
        q1 = measured_angle(leg_x[1], draw1, sensor_noise, resolution)
        has_qd, dq0, dq1 = False, math.nan, math.nan
        m0, m1, tp0, tp1 = leg_x[4], leg_x[5], leg_x[6], leg_x[7]
    else:
        t, q0, q1 = sensor[0], sensor[1], sensor[2]
        has_qd, dq0, dq1 = sensor[3] != 0.0, sensor[4], sensor[5]
        m0, m1, tp0, tp1 = sensor[6], sensor[7], sensor[8], sensor[9]
    # 2. q̇.
    w0, w1 = joint_rate(rate, q0, q1, has_qd, dq0, dq1, dt, alpha)
    # 3. The law, the supervisor, â's step.
    last0, last1 = sup[LAST_TAU0], sup[LAST_TAU1]
    r, v, law = supervised_step(q0, q1, w0, w1, m0, m1, law_wanted, l1, l2, a_law, a_hat, s0, track, table, field,
                                adaptation, switches, blend_from, dt, t_safe, t_valid, sup[0] != 0.0, sup[1],
                                int(sup[2]), last0, last1, stop, device_stop, device_fault, q_min, q_max, velocity,
                                band_lo, band_hi, tau_limit, rate_limit, timeout, lost_after, ramp_s, bits, W, Y,
                                a_dot, joint, target)  # fmt: skip
    risen = keep_leg(sup, v)
    tau0, tau1 = v[0], v[1]
    c0, c1 = (r.tau_hip, r.tau_knee) if law else (0.0, 0.0)
    keep_event_inputs(event_in, q0, q1, w0, w1, c0, c1, last0, last1, v[8], m0, m1)
    if law:
        for i in range(LAW_OUT):
            law_out[i] = r[i]
    # 4. Plant.
    if simulate and advance:
        advance_leg(leg_x, leg_counter, tau0, tau1, noise0, noise1, patient, theta, leg_l1, leg_l2, dt, substeps,
                    end_stops, stop_min, stop_max)  # fmt: skip
    # 5. Telemetry.
    row = ring[slot]
    row[T], row[TICK], row[Q], row[Q + 1], row[QD], row[QD + 1] = t, tick, q0, q1, w0, w1
    if law:
        row[FOOT], row[FOOT + 1], row[P_D], row[P_D + 1] = r.foot_x, r.foot_y, r.px, r.py
        row[T_HAT], row[T_HAT + 1], row[N_HAT], row[N_HAT + 1] = r.tx, r.ty, r.ty, -r.tx
        row[D], row[S] = r.d, unwrap_phase(unwrap, r.s, phase_table[4])
        row[PHASE] = gait_phase_at(phase_table[0], phase_table[1], phase_table[2], phase_table[3], phase_table[4],
                                   r.s)  # fmt: skip
        row[V_M], row[V_M + 1], row[F_TOTAL], row[F_TOTAL + 1] = r.v_t, r.v_n, r.field_t, r.field_n
        row[F], row[F + 1] = r.force_t, r.force_n
    else:
        for c in (P_D, P_D + 1, T_HAT, T_HAT + 1, N_HAT, N_HAT + 1, D, S, PHASE, V_M, V_M + 1, F_TOTAL,
                  F_TOTAL + 1, F, F + 1):  # fmt: skip
            row[c] = math.nan
        row[FOOT], row[FOOT + 1] = foot_xy(l1, l2, q0, q1)
    row[TAU_CMD], row[TAU_CMD + 1], row[TAU], row[TAU + 1] = c0, c1, tau0, tau1
    row[TAU_PATIENT], row[TAU_PATIENT + 1] = tp0, tp1
    for i in range(8):
        row[A_HAT + i], row[A_TRUE + i] = a_law[i], a_true[i]
    row[MODE], row[ASSISTANCE], row[TUNNEL], row[COMPENSATION] = settings[0], settings[1], settings[2], settings[3]
    row[PERIOD], row[PERIOD_ERROR], row[OVERRUNS], row[SPEED] = settings[4], settings[5], settings[6], settings[7]
    row[ARM_SCALE], row[FAULTS], row[LATCHED] = v[6], v[2], v[3]
    flags = flags_in | (FLAG_SATURATED if v[4] else 0) | (0 if v[7] else FLAG_DISARMED)
    flags |= FLAG_FAULT if (faulted_before or v[3] != 0) else 0
    if simulate and leg_counter[0] < leg_counter[1]:
        flags |= FLAG_PUSHING
    row[FLAGS] = flags
    return law, risen, v[5]
