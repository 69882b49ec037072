"""The simulated plant, compiled once for every loop: the leg's q̈, RK4 over a control period, the patient.

One implementation: ``SimulatedLeg`` (the single-leg loop), ``simulate_sampled`` and the batched loop
(``batch.kernels``, a loop over legs) call these functions, and nothing else computes them.

- ``joint_acceleration``: q̈ from τ = M(q) q̈ + C(q, q̇) q̇ + G(q) in closed form (docs/formulation.md
  §Dynamics), a = (a1 … a8) the leg's parameters (``leg_model``), l1 the thigh length [m].
- ``rk4_period``: ``substeps`` classical Runge–Kutta steps under a torque held over the control period
  (zero-order hold), from (q1, q2, q̇1, q̇2); returns the state after the period.
- ``patient_torque``: the simulated patient's joint torque (``sim.patient`` gives the model and its
  signs) for leg ``i`` of ``PatientArrays``: effort · [τ_ID(φ) + K_pd (q_d(φ) − q) + D_pd (q̇_d(φ) − q̇)],
  then the flexion strengths, spasticity, tremor and passive damping; φ is the patient's own clock.
  The desired gait q_d(φ) is the periodic cubic spline of ``DesiredGait`` (its coefficients, evaluated
  here), τ_ID its inverse dynamics with the leg's true parameters.
- ``advance_clock``: the patient's gait clock over one control period; entrained (``PatientModel.entrainment``
  > 0), it is pulled toward the leg's own gait phase (``sim.patient`` gives the law).
- ``leg_period``: one control period of leg ``i``: the patient's torque at its start (held, as a
  patient's torque is over a sample), then ``rk4_period`` under τ + τ_p, and the clock's period.

Legs are rows: ``PatientArrays`` holds one row per leg, and a single leg is arrays of length 1.
Compiled with the project's options (``exoffc_core.jit``); each is also a plain Python function
(``.py_func``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from exoffc_core.jit import njit


def joint_acceleration(a, l1, q1, q2, w1, w2, t1, t2, xp=math):
    """q̈ = M⁻¹ (τ − C q̇ − G) of the leg (``leg_model.forward_dynamics`` in closed form), as (q̈1, q̈2).

    Scalars with ``xp=math`` (compiled below); the same formula on arrays with ``xp=numpy``.
    """
    c2, s2 = xp.cos(q2), xp.sin(q2)
    k = l1 * (a[0] * c2 + a[1] * s2)
    h = l1 * (a[1] * c2 - a[0] * s2)
    s12, c12 = xp.sin(q1 + q2), xp.cos(q1 + q2)
    g2 = -(a[4] * s12 - a[5] * c12)
    g1 = g2 - (a[7] * xp.sin(q1) - a[6] * xp.cos(q1))
    r1 = t1 - h * w2 * w1 - h * (w1 + w2) * w2 - g1
    r2 = t2 + h * w1 * w1 - g2
    m11, m12, m22 = a[3] + 2.0 * k, a[2] + k, a[2]
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


_accel = njit(joint_acceleration)


@njit
def rk4_period(a, l1, x0, x1, x2, x3, t1, t2, period, substeps):
    """(q1, q2, q̇1, q̇2) after ``substeps`` RK4 steps of period / substeps [s] under held (t1, t2) [N·m].

    ``a``: the 8 parameters as a tuple; angles [rad], rates [rad/s].
    """
    h = period / substeps
    half, sixth = 0.5 * h, h / 6.0
    for _ in range(substeps):
        a1, b1 = _accel(a, l1, x0, x1, x2, x3, t1, t2)
        k10, k11, k12, k13 = x2, x3, a1, b1
        y0, y1, y2, y3 = x0 + half * k10, x1 + half * k11, x2 + half * k12, x3 + half * k13
        a2, b2 = _accel(a, l1, y0, y1, y2, y3, t1, t2)
        k20, k21, k22, k23 = y2, y3, a2, b2
        y0, y1, y2, y3 = x0 + half * k20, x1 + half * k21, x2 + half * k22, x3 + half * k23
        a3, b3 = _accel(a, l1, y0, y1, y2, y3, t1, t2)
        k30, k31, k32, k33 = y2, y3, a3, b3
        y0, y1, y2, y3 = x0 + h * k30, x1 + h * k31, x2 + h * k32, x3 + h * k33
        a4, b4 = _accel(a, l1, y0, y1, y2, y3, t1, t2)
        k40, k41, k42, k43 = y2, y3, a4, b4
        x0 = x0 + sixth * (k10 + 2 * k20 + 2 * k30 + k40)
        x1 = x1 + sixth * (k11 + 2 * k21 + 2 * k31 + k41)
        x2 = x2 + sixth * (k12 + 2 * k22 + 2 * k32 + k42)
        x3 = x3 + sixth * (k13 + 2 * k23 + 2 * k33 + k43)
    return x0, x1, x2, x3


class PatientArrays(NamedTuple):
    """The simulated patients of N legs, one row per leg (float64 unless said; torques [N·m], rates [rad/s])."""

    active: bool
    """Whether any leg walks along (effort > 0): the gait tables are read only then."""
    start_phase: np.ndarray
    """Gait phase of each patient's clock at t = 0, (N,)."""
    cycle_time: np.ndarray
    """T_cycle [s], (N,)."""
    breaks: np.ndarray
    """Phases of the gait splines' knots, (S + 1,) (one grid for every table)."""
    table: np.ndarray
    """Spline coefficients of q_d, q̇_d, q̈_d per table and segment, (G, S, 4 + 3 + 2, 2), highest power first."""
    which: np.ndarray
    """The table of each leg, (N,) int64."""
    theta: np.ndarray
    """True parameters a, (N, 8)."""
    l1: np.ndarray
    """Thigh lengths [m], (N,)."""
    effort: np.ndarray
    pd_stiffness: np.ndarray
    pd_damping: np.ndarray
    knee_strength: np.ndarray
    hip_strength: np.ndarray
    spasticity: np.ndarray
    """(hip, knee) per leg, (N, 2)."""
    spasticity_threshold: np.ndarray
    tremor_amplitude: np.ndarray
    tremor_frequency: np.ndarray
    passive_damping: np.ndarray
    entrainment: np.ndarray
    """K_e [1/s] per leg: the clock's coupling to the leg's own phase (0: a free clock, φ = φ_0 + t / T)."""
    clock: np.ndarray
    """The entrained clocks' phase φ now, (N,): state, advanced by ``advance_clock`` (unused where K_e = 0)."""


def patient_arrays(patients, tables, which, theta, l1, start_phase, cycle_time) -> PatientArrays:
    """``PatientArrays`` of ``PatientModel``s, the gait ``tables`` ((S, 9, 2) each, one ``breaks`` grid:
    ``DesiredGait.kernel_table``) and each leg's table index ``which``; contiguous, as the kernels read them."""

    def col(name: str) -> np.ndarray:
        return np.array([getattr(p, name) for p in patients], dtype=float)

    effort = col("effort")
    active = bool(np.any(effort > 0.0))
    if active:
        table, breaks = np.stack([t for t, _ in tables]), tables[0][1]
    else:
        table, breaks = np.zeros((1, 1, 9, 2)), np.zeros(1)

    def f(x) -> np.ndarray:
        return np.ascontiguousarray(x, dtype=np.float64)

    return PatientArrays(
        active=active, start_phase=f(start_phase), cycle_time=f(cycle_time), breaks=f(breaks), table=f(table),
        which=np.ascontiguousarray(which, dtype=np.int64), theta=f(theta), l1=f(l1), effort=effort,
        pd_stiffness=col("pd_stiffness"), pd_damping=col("pd_damping"), knee_strength=col("knee_flexion_strength"),
        hip_strength=col("hip_flexion_strength"), spasticity=f([p.spasticity for p in patients]),
        spasticity_threshold=col("spasticity_threshold"), tremor_amplitude=col("tremor_amplitude"),
        tremor_frequency=col("tremor_frequency"), passive_damping=col("passive_damping"),
        entrainment=col("entrainment"), clock=np.array(start_phase, dtype=np.float64) % 1.0,
    )  # fmt: skip


@njit
def _poly(c, off, deg, s, j):
    # Σ_k c[off + deg − k, j] s^k (scipy's PPoly order: highest power first in c).
    res = 0.0
    z = 1.0
    for kp in range(deg + 1):
        res = res + c[off + deg - kp, j] * z
        if kp < deg:
            z = z * s
    return res


@njit
def _remainder_2pi(e):
    # math.remainder(e, 2π) (e itself for |e| ≤ π: every sample of a walking leg).
    return e if abs(e) <= math.pi else e - 2 * math.pi * np.rint(e / (2 * math.pi))


@njit
def patient_phase(i, t, p):
    """The gait phase of leg ``i``'s patient clock at time t [s]: φ_0 + t / T (free), or the entrained clock's."""
    if p.entrainment[i] > 0.0:
        return p.clock[i]
    return (p.start_phase[i] + t / p.cycle_time[i]) % 1.0


@njit
def _gait_segment(p, ph):
    # searchsorted(breaks, ph, side="right") − 1, within the table's segments.
    lo, hi = 0, p.breaks.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if ph < p.breaks[mid]:
            hi = mid
        else:
            lo = mid + 1
    return min(max(lo - 1, 0), p.table.shape[1] - 1)


ENTRAINMENT_REACH = 0.25
"""[cycles]: the largest phase error the entrained clock responds to (farther, the pull saturates)."""


ENTRAINMENT_GRID = 25
"""Phases tried across ±``ENTRAINMENT_REACH`` before the Gauss–Newton refinement (every 0.021 cycle)."""


@njit
def _pose_residual(p, i, ph, q0, q1):
    # q_d(φ) − q (the hip wrapped to ±π) and dq_d/dφ [rad per cycle] at phase φ of leg i's desired gait.
    ph = ph % 1.0
    k = _gait_segment(p, ph)
    s = ph - p.breaks[k]
    c = p.table[p.which[i], k]
    r0 = _remainder_2pi(_poly(c, 0, 3, s, 0) - q0)
    return r0, _poly(c, 0, 3, s, 1) - q1, _poly(c, 4, 2, s, 0), _poly(c, 4, 2, s, 1)


@njit
def leg_phase_error(i, q0, q1, p):
    """How far the leg's own gait phase lies ahead of leg ``i``'s clock φ [cycles], within ±``ENTRAINMENT_REACH``:
    the phase φ + e whose desired pose q_d is nearest the joint angles q (the best of ``ENTRAINMENT_GRID`` phases,
    then two Gauss–Newton steps on ½ |q_d(φ + e) − q|²)."""
    best, best_e = math.inf, 0.0
    for j in range(ENTRAINMENT_GRID):
        e = ENTRAINMENT_REACH * (2.0 * j / (ENTRAINMENT_GRID - 1) - 1.0)
        r0, r1, _, _ = _pose_residual(p, i, p.clock[i] + e, q0, q1)
        if r0 * r0 + r1 * r1 < best:
            best, best_e = r0 * r0 + r1 * r1, e
    e = best_e
    for _ in range(2):
        r0, r1, g0, g1 = _pose_residual(p, i, p.clock[i] + e, q0, q1)
        gg = g0 * g0 + g1 * g1
        if gg <= 0.0:
            break
        e = min(max(e - (r0 * g0 + r1 * g1) / gg, -ENTRAINMENT_REACH), ENTRAINMENT_REACH)
    return e


@njit
def advance_clock(i, period, q0, q1, p):
    """Leg ``i``'s entrained clock over one period [s]: φ ← φ + T_s (1/T + K_e e), e the leg's phase error
    (``leg_phase_error``) at the period's start (a free clock has no state to advance)."""
    if p.active and p.entrainment[i] > 0.0:
        e = leg_phase_error(i, q0, q1, p)
        p.clock[i] = (p.clock[i] + period * (1.0 / p.cycle_time[i] + p.entrainment[i] * e)) % 1.0


@njit
def patient_torque(i, t, q0, q1, w0, w1, p):
    """The patient's torque (τ1, τ2) [N·m] of leg ``i`` of ``p`` (``PatientArrays``) at time t [s], true state."""
    tau0, tau1 = 0.0, 0.0
    if p.active:
        ph = patient_phase(i, t, p)  # the patient's own gait phase
        w = 1.0 / p.cycle_time[i]
        k = _gait_segment(p, ph)
        s = ph - p.breaks[k]
        c = p.table[p.which[i], k]
        qd0, qd1 = _poly(c, 0, 3, s, 0), _poly(c, 0, 3, s, 1)
        vd0, vd1 = _poly(c, 4, 2, s, 0) * w, _poly(c, 4, 2, s, 1) * w
        ad0, ad1 = _poly(c, 7, 1, s, 0) * w * w, _poly(c, 7, 1, s, 1) * w * w
        e = _remainder_2pi(qd0 - q0)
        pd0 = p.pd_stiffness[i] * e + p.pd_damping[i] * (vd0 - w0)
        pd1 = p.pd_stiffness[i] * (qd1 - q1) + p.pd_damping[i] * (vd1 - w1)
        # τ_ID = M(q_d) q̈_d + C(q_d, q̇_d) q̇_d + G(q_d) (leg_model.inverse_dynamics).
        a0, a1, a2, a3 = p.theta[i, 0], p.theta[i, 1], p.theta[i, 2], p.theta[i, 3]
        a4, a5, a6, a7 = p.theta[i, 4], p.theta[i, 5], p.theta[i, 6], p.theta[i, 7]
        c2, s2 = np.cos(qd1), np.sin(qd1)
        kk = p.l1[i] * (a0 * c2 + a1 * s2)
        m12 = a2 + kk
        hh = p.l1[i] * (a1 * c2 - a0 * s2)
        s12, c12 = np.sin(qd0 + qd1), np.cos(qd0 + qd1)
        g2 = -(a4 * s12 - a5 * c12)
        g1 = g2 - (a7 * np.sin(qd0) - a6 * np.cos(qd0))
        id0 = (a3 + 2.0 * kk) * ad0 + m12 * ad1 + (hh * vd1 * vd0 + hh * (vd0 + vd1) * vd1) + g1
        id1 = m12 * ad0 + a2 * ad1 + (-hh * vd0 * vd0 + 0.0 * vd1) + g2
        if p.effort[i] > 0.0:
            tau0, tau1 = p.effort[i] * (id0 + pd0), p.effort[i] * (id1 + pd1)
        if tau1 > 0.0:
            tau1 = tau1 * p.knee_strength[i]
        if tau0 < 0.0:
            tau0 = tau0 * p.hip_strength[i]
    out0, out1 = 0.0, 0.0
    for j in range(2):
        v = w0 if j == 0 else w1
        tj = tau0 if j == 0 else tau1
        excess = abs(v) - p.spasticity_threshold[i]
        if p.spasticity[i, j] > 0.0 and excess > 0.0:
            tj = tj - p.spasticity[i, j] * excess * math.copysign(1.0, v)
        if p.tremor_amplitude[i] > 0.0:
            wt = 2 * math.pi * p.tremor_frequency[i] * t
            tj = tj + p.tremor_amplitude[i] * (np.sin(wt) if j == 0 else np.sin(wt + 1.3))
        if j == 0:
            out0 = tj - p.passive_damping[i] * v
        else:
            out1 = tj - p.passive_damping[i] * v
    return out0, out1


@njit
def leg_row(theta, i):
    """Row i of θ (N, 8) as the tuple ``rk4_period`` takes."""
    return (theta[i, 0], theta[i, 1], theta[i, 2], theta[i, 3], theta[i, 4], theta[i, 5], theta[i, 6], theta[i, 7])


@njit
def leg_period(i, t, q, qd, tau, period, substeps, p, tau_p, q_out, qd_out):
    """One control period of leg ``i`` (rows of q, q̇, τ (N, 2)): τ_p at its start into ``tau_p[i]``, held, then
    ``rk4_period`` under τ + τ_p into ``q_out[i]``, ``qd_out[i]``."""
    x0, x1, x2, x3 = q[i, 0], q[i, 1], qd[i, 0], qd[i, 1]
    p0, p1 = patient_torque(i, t, x0, x1, x2, x3, p)
    advance_clock(i, period, x0, x1, p)
    tau_p[i, 0], tau_p[i, 1] = p0, p1
    y = rk4_period(leg_row(p.theta, i), p.l1[i], x0, x1, x2, x3, tau[i, 0] + p0, tau[i, 1] + p1, period, substeps)
    q_out[i, 0], q_out[i, 1], qd_out[i, 0], qd_out[i, 1] = y
