"""The ticks of ``simulate_sampled``, compiled: the true state → the supervised law step → the leg, many ticks in
one call.

Each tick is the control loop's arithmetic on an ideal sensor (the true q and q̇, the torque held since the last
tick as the measured one): ``safety.supervised_step_kernel.supervised_step`` (the state judged, the law, the
supervisor on its command, â's step), the supervisor's new state kept (``supervise_kernel.keep_leg``), the
tick's samples recorded, then the leg under the held torque for one period (``plant_kernels.rk4_period``). The
ticks run without Python between them; the call returns after the last tick or after a tick where a fault rose
(``simulate_sampled`` then logs that tick's fault events, from ``event_in``, and calls again).
"""

from __future__ import annotations

import math

from exoffc_core.jit import njit
from exoffc_core.model.kinematics_kernel import foot_xy
from exoffc_core.model.path_kernels import unwrap_phase
from exoffc_core.safety.supervise_kernel import ARMED, LAST_TAU0, LAST_TAU1, LATCHED, keep_leg
from exoffc_core.safety.supervised_step_kernel import keep_event_inputs, supervised_step
from exoffc_core.sim.plant_kernels import rk4_period

PHASE_STATE = 5
"""Floats of ``phase``: σ the law continues from [m], whether it tracks from it (1.0; 0.0: σ is the start's
global projection), then ``path_kernels.unwrap_phase``'s state (σ unwrapped [m], the previous σ, whether held)."""


@njit
def sampled_ticks(k_from, k_to, advance, x, plant_a, plant_l1, plant_l2, substeps, l1, l2, a_law, a_hat, phase, table,
                  field, adaptation, switches, blend_from, dt, sup, q_min, q_max, velocity, band_lo, band_hi, tau_limit,
                  rate_limit, timeout, ramp_s, bits, W, Y, a_dot, joint, target, event_in, rec_q, rec_qd, rec_foot,
                  rec_F, rec_tau, rec_cmd, rec_a, rec_d, rec_s, rec_v):  # fmt: skip
    """Ticks ``k_from`` … ``k_to`` − 1 (module docstring); returns (the tick after the last one run, the faults that
    rose on that last one: 0 unless the call stopped early).

    Args:
        advance: Integrate the leg over each tick (False: the caller does, with its own patient torque).
        x: (4,) in/out: the leg's true q1, q2 [rad], q̇1, q̇2 [rad/s].
        plant_a, plant_l1, plant_l2, substeps: The leg's true parameters (a tuple of 8), its lengths [m], RK4 steps
            per period.
        l1 … blend_from: ``supervised_step``'s law arguments (``a_law`` the parameters the law applies).
        phase: (``PHASE_STATE``,) in/out: where the law's σ is.
        dt: The tick period T [s]; tick k is at t = k T.
        sup: (``supervise_kernel.LEG_STATE``,) in/out: the supervisor's state.
        q_min … bits: ``supervise_leg``'s limits, timeout [s], arming ramp [s] and bits.
        W, Y, a_dot, joint, target, event_in: Work arrays (the last tick's).
        rec_*: Per-tick samples, row k written: q, q̇, the foot [m], F_total [N], τ sent and commanded [N·m], the law's
            parameters before the tick, d [m], σ unwrapped [m], v_t [m/s] (NaN without the law; foot from q then).
    """
    for k in range(k_from, k_to):
        t = k * dt
        q0, q1, w0, w1 = x[0], x[1], x[2], x[3]
        for i in range(8):
            rec_a[k, i] = a_law[i]
        last0, last1 = sup[LAST_TAU0], sup[LAST_TAU1]
        wanted = sup[ARMED] != 0.0 and sup[LATCHED] == 0.0
        r, v, law = supervised_step(q0, q1, w0, w1, last0, last1, wanted, l1, l2, a_law, a_hat, phase[0],
                                    phase[1] != 0.0, table, field, adaptation, switches, blend_from, dt, t, t,
                                    sup[ARMED] != 0.0, sup[1], int(sup[LATCHED]), last0, last1, False, False, False,
                                    q_min, q_max, velocity, band_lo, band_hi, tau_limit, rate_limit, timeout, timeout,
                                    ramp_s, bits, W, Y, a_dot, joint, target)  # fmt: skip
        risen = keep_leg(sup, v)
        tau0, tau1 = v[0], v[1]
        rec_q[k, 0], rec_q[k, 1], rec_qd[k, 0], rec_qd[k, 1] = q0, q1, w0, w1
        rec_tau[k, 0], rec_tau[k, 1] = tau0, tau1
        if law:
            phase[0], phase[1] = r.s, 1.0
            rec_foot[k, 0], rec_foot[k, 1], rec_F[k, 0], rec_F[k, 1] = r.foot_x, r.foot_y, r.field_t, r.field_n
            rec_cmd[k, 0], rec_cmd[k, 1] = r.tau_hip, r.tau_knee
            rec_d[k], rec_s[k], rec_v[k] = r.d, unwrap_phase(phase[2:5], r.s, table[6]), r.v_t
            c0, c1 = r.tau_hip, r.tau_knee
        else:
            rec_foot[k, 0], rec_foot[k, 1] = foot_xy(plant_l1, plant_l2, q0, q1)
            rec_F[k, 0] = rec_F[k, 1] = math.nan
            rec_cmd[k, 0] = rec_cmd[k, 1] = 0.0
            rec_d[k] = rec_s[k] = rec_v[k] = math.nan
            c0 = c1 = 0.0
        if advance:
            x[0], x[1], x[2], x[3] = rk4_period(plant_a, plant_l1, q0, q1, w0, w1, tau0, tau1, dt, substeps)
        if risen != 0:
            keep_event_inputs(event_in, q0, q1, w0, w1, c0, c1, last0, last1, v[8], last0, last1)
            return k + 1, risen
    return k_to, 0
