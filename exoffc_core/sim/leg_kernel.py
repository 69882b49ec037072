"""One control period of the simulated leg, compiled: what ``SimulatedLeg.apply`` does, and the loop's
compiled tick does for a simulated plant (one implementation; both call ``advance_leg``).

The leg's state lives in two arrays (``SimulatedLeg.x``, ``SimulatedLeg.counter``):

- ``x`` (``LEG_STATE`` floats): true q1, q2 [rad], q̇1, q̇2 [rad/s], the torque held over the last period
  τ1, τ2 and the patient's τ_p1, τ_p2 over it [N·m], the external push's force at the foot fx, fy [N];
- ``counter`` (int64): the control sample k (time t = k T) and the sample at which the push ends.

A period: the patient's torque at its start (``plant_kernels.patient_torque``, plus the torque noise the
caller drew for sample k), held, and the patient's clock advanced over the period (``plant_kernels.advance_clock``);
the push as Jᵀ f while k is before its end; ``plant_kernels.rk4_period``
under τ + τ_p (+ push); then the device's end stops (a joint past one is put on it, its outward velocity
lost); k advances.
"""

from __future__ import annotations

import numpy as np

from exoffc_core.jit import njit
from exoffc_core.model.kinematics_kernel import joint_torque_of_force
from exoffc_core.sim.plant_kernels import advance_clock, patient_torque, rk4_period

LEG_STATE = 10
"""Floats of ``x``: q1, q2, q̇1, q̇2, τ1, τ2, τ_p1, τ_p2, push fx, fy."""


@njit
def advance_leg(x, counter, tau0, tau1, noise0, noise1, patient, theta, l1, l2, period, substeps, stops, q_min,
                q_max):  # fmt: skip
    """Hold (τ0, τ1) [N·m] for one period and advance the leg (module docstring); ``noise`` is this sample's
    torque noise [N·m] (zero without); ``stops``: apply the end stops (q_min, q_max) [rad]."""
    k = counter[0]
    q0, q1, w0, w1 = x[0], x[1], x[2], x[3]
    p0, p1 = patient_torque(0, k * period, q0, q1, w0, w1, patient)
    advance_clock(0, period, q0, q1, patient)
    p0, p1 = p0 + noise0, p1 + noise1
    x[4], x[5], x[6], x[7] = tau0, tau1, p0, p1
    t1, t2 = tau0 + p0, tau1 + p1
    if k < counter[1]:
        f0, f1 = joint_torque_of_force(l1, l2, q0, q1, x[8], x[9])
        t1, t2 = t1 + f0, t2 + f1
    y0, y1, y2, y3 = rk4_period(theta, l1, q0, q1, w0, w1, t1, t2, period, substeps)
    if stops:
        y0, y2 = _at_the_stops(y0, y2, q_min[0], q_max[0])
        y1, y3 = _at_the_stops(y1, y3, q_min[1], q_max[1])
    x[0], x[1], x[2], x[3] = y0, y1, y2, y3
    counter[0] = k + 1


@njit
def _at_the_stops(q, w, lo, hi):
    # One joint (angle q [rad], rate w [rad/s]) against its end stops: past one, put on it, its outward rate lost.
    if q < lo:
        return lo, (0.0 if w < 0.0 else w)
    if q > hi:
        return hi, (0.0 if w > 0.0 else w)
    return q, w


@njit
def measured_angle(q, noise, sensor_noise, resolution):
    """What an encoder reports for a true angle q [rad]: ``sensor_noise`` × this sample's ``noise`` added (when
    > 0), then rounded to ``resolution`` [rad] (when > 0; 0: an ideal encoder)."""
    out = q + sensor_noise * noise if sensor_noise > 0.0 else q
    if resolution > 0.0:
        out = np.rint(out / resolution) * resolution
    return out
