"""N simulated legs at once: the plant of ``plant.SimulatedLeg`` (leg and patient) and the q̇ estimator, vectorized.

``rk4_steps`` is ``simulation.rk4_step`` (classical RK4, zero-order-hold torque) repeated
``substeps`` times per control period, with ``simulation.joint_acceleration`` itself (τ = M q̈ + C q̇ + G,
docs/formulation.md §Dynamics) evaluated on arrays of shape (N,). ``BatchVelocity`` is
``velocity.VelocityEstimator`` per leg: backward difference (hip
angle difference wrapped to (−π, π]) through a first-order low-pass. ``BatchPatient`` is
``patient.SimulatedPatient.torque`` per leg, evaluated once per control period and held, as
``SimulatedLeg.apply`` does. ``plant_period`` is one control period of both (what ``run_batch`` calls).

With the numba backend (``batch_kernels``) these run as compiled loops over legs; the numpy
functions here (``rk4_steps_numpy``, ``BatchPatient.torque_numpy``) stay the reference they are tested against.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

from exoffc_core.batch import kernels as batch_kernels
from exoffc_core.batch.rk4_reference import rk4_steps_numpy
from exoffc_core.control.velocity import VelocityEstimator
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.sim.patient import DesiredGait, PatientModel


def rk4_steps(
    theta: np.ndarray, l1: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, period: float, substeps: int
) -> tuple[np.ndarray, np.ndarray]:
    """Advance N legs by one control period [s] under held torques: ``substeps`` RK4 steps each.

    The compiled kernel (``batch_kernels.rk4``, the same ``joint_acceleration``) when the backend is numba,
    else ``rk4_steps_numpy``; arguments and result as ``rk4_steps_numpy``.
    """
    if batch_kernels.use_kernels():
        return batch_kernels.rk4(theta, l1, q, qd, tau, period, substeps)
    return rk4_steps_numpy(theta, l1, q, qd, tau, period, substeps)


def plant_period(
    patient: BatchPatient,
    theta: np.ndarray,
    l1: np.ndarray,
    t: float,
    q: np.ndarray,
    qd: np.ndarray,
    tau: np.ndarray,
    period: float,
    substeps: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One control period of N legs (``SimulatedLeg.apply``): the patients' torques at its start, held, then
    ``rk4_steps`` under τ + τ_patient.

    Args:
        patient: The legs' patients.
        theta: True parameters a per leg, shape (N, 8).
        l1: Thigh lengths [m], shape (N,).
        t: Time at the period's start [s].
        q: Joint angles [rad], shape (N, 2).
        qd: Joint rates [rad/s], shape (N, 2) (true, not estimated).
        tau: The controller's torques held over the period [N·m], shape (N, 2).
        period: T [s].
        substeps: RK4 steps per period.

    Returns:
        (q, q̇) after the period and τ_patient over it [N·m], shapes (N, 2).
    """  # fmt: skip
    if batch_kernels.use_kernels():
        return batch_kernels.plant(t, q, qd, tau, period, substeps, patient._kernel_args)  # one pass over the legs
    tau_p = patient.torque_numpy(t, q, qd)
    q, qd = rk4_steps_numpy(theta, l1, q, qd, tau + tau_p, period, substeps)
    return q, qd, tau_p


class BatchVelocity:
    """``VelocityEstimator`` for N legs (the same α and the same first sample: q̇ = 0).

    Args:
        n_legs: N.
        period: Sample period T [s].
        cutoff_hz: Low-pass cutoff f_c [Hz].
    """

    def __init__(self, n_legs: int, period: float, cutoff_hz: float = 200.0) -> None:
        self.alpha = VelocityEstimator(period, cutoff_hz).alpha  # validates, and one formula for α
        self.period = period
        self._q: np.ndarray | None = None
        self._qd = np.zeros((n_legs, 2))

    def update(self, q: np.ndarray) -> np.ndarray:
        """Feed one sample of angles [rad], shape (N, 2); returns the rate estimates [rad/s], shape (N, 2)."""
        if self._q is not None:
            dq = q - self._q
            # math.remainder(x, 2π) is x itself for |x| ≤ π (every sample of a running leg).
            hip = dq[:, 0]
            wrapped = np.where(np.abs(hip) <= math.pi, hip, hip - 2 * math.pi * np.round(hip / (2 * math.pi)))
            raw = np.stack([wrapped, dq[:, 1]], axis=-1) / self.period
            self._qd = self._qd + self.alpha * (raw - self._qd)
        self._q = q.copy()
        return self._qd.copy()


@functools.lru_cache(maxsize=64)
def _gait_table(path: GaitPath) -> tuple[np.ndarray, np.ndarray]:
    # q_d(φ) depends on the path only (θ enters τ_ID at evaluation): one table per path. The
    # periodic splines of q_d, q̇_d, q̈_d are read from ``DesiredGait`` itself (same coefficients).
    g = DesiredGait(path, np.zeros(8))
    table, breaks = g.spline_table()  # (4 + 3 + 2, segments, 2)
    return np.ascontiguousarray(np.transpose(table, (1, 0, 2))), breaks


def _poly(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Σ_k c[deg − k] s^k, lowest power first (scipy's ``PPoly`` evaluation), c shape (N, deg + 1, 2)."""
    deg = c.shape[1] - 1
    res = np.zeros((c.shape[0], 2))
    z = np.ones((c.shape[0], 1))
    for kp in range(deg + 1):
        res = res + c[:, deg - kp] * z
        if kp < deg:
            z = z * s[:, None]
    return res


class BatchPatient:
    """``patient.SimulatedPatient.torque`` for N legs (no torque noise: refused by ``LegBatch``).

    τ_p = effort · [τ_ID(φ) + K_pd (q_d(φ) − q) + D_pd (q̇_d(φ) − q̇)], then the flexion
    strengths, spasticity, tremor and passive damping, with φ the patient's own gait clock.

    Args:
        patients: The patient models, one per leg.
        paths: The legs' paths (the desired gait q_d is built from each).
        theta: True parameters a per leg, shape (N, 8).
        l1: Thigh lengths [m], shape (N,).
        start_phase: Gait phase of each patient's clock at t = 0, shape (N,).
        default_cycle_time: T_cycle [s] per leg where the model gives none, shape (N,).
    """

    def __init__(self, patients: Sequence[PatientModel], paths: Sequence[GaitPath], theta: np.ndarray,
                 l1: np.ndarray, start_phase: np.ndarray, default_cycle_time: np.ndarray) -> None:  # fmt: skip
        def col(name: str) -> np.ndarray:
            return np.array([getattr(p, name) for p in patients], dtype=float)

        self.effort = col("effort")
        self.active = bool(np.any(self.effort > 0.0))
        self.cycle_time = np.array([p.cycle_time or c for p, c in zip(patients, default_cycle_time)])
        self.start_phase = np.asarray(start_phase, dtype=float)
        self.pd_stiffness, self.pd_damping = col("pd_stiffness"), col("pd_damping")
        self.knee_strength, self.hip_strength = col("knee_flexion_strength"), col("hip_flexion_strength")
        self.spasticity = np.array([p.spasticity for p in patients], dtype=float)
        self.spasticity_threshold = col("spasticity_threshold")
        self.tremor_amplitude, self.tremor_frequency = col("tremor_amplitude"), col("tremor_frequency")
        self.passive_damping = col("passive_damping")
        self.theta = tuple(np.ascontiguousarray(theta[:, j]) for j in range(8))
        self.l1 = l1
        self._breaks, self._table, self._which = np.zeros(1), np.zeros((1, 1, 9, 2)), np.zeros(len(patients), np.int64)
        if self.active:
            unique = {id(p): p for p in paths}
            slot = {key: u for u, key in enumerate(unique)}
            tables = [_gait_table(p) for p in unique.values()]
            self._breaks = tables[0][1]
            self._table = np.stack([t for t, _ in tables])
            self._which = np.array([slot[id(p)] for p in paths])
        # What the compiled kernel reads, contiguous float64 (int64 for the table index).
        f = batch_kernels.as_float64
        self._kernel_args = (
            bool(self.active), f(self.start_phase), f(self.cycle_time), f(self._breaks), f(self._table),
            np.ascontiguousarray(self._which, dtype=np.int64), f(theta), f(l1), f(self.effort), f(self.pd_stiffness),
            f(self.pd_damping), f(self.knee_strength), f(self.hip_strength), f(self.spasticity),
            f(self.spasticity_threshold), f(self.tremor_amplitude), f(self.tremor_frequency), f(self.passive_damping),
        )  # fmt: skip

    def _desired(self, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``DesiredGait.pose``: q_d [rad], q̇_d [rad/s], q̈_d [rad/s²], shapes (N, 2)."""
        p = np.mod(phase, 1.0)
        w = 1.0 / self.cycle_time[:, None]
        i = np.clip(np.searchsorted(self._breaks, p, side="right") - 1, 0, self._table.shape[1] - 1)
        s = p - self._breaks[i]
        c = self._table[self._which, i]
        return _poly(c[:, 0:4], s), _poly(c[:, 4:7], s) * w, _poly(c[:, 7:9], s) * w * w

    def _inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """``leg_model.inverse_dynamics``: M q̈ + C q̇ + G [N·m], shape (N, 2)."""
        a, l1 = self.theta, self.l1
        q1, q2 = q[:, 0], q[:, 1]
        c2, s2 = np.cos(q2), np.sin(q2)
        k = l1 * (a[0] * c2 + a[1] * s2)
        m12 = a[2] + k
        h = l1 * (a[1] * c2 - a[0] * s2)
        s12, c12 = np.sin(q1 + q2), np.cos(q1 + q2)
        g2 = -(a[4] * s12 - a[5] * c12)
        g1 = g2 - (a[7] * np.sin(q1) - a[6] * np.cos(q1))
        t1 = (
            (a[3] + 2.0 * k) * qdd[:, 0]
            + m12 * qdd[:, 1]
            + (h * qd[:, 1] * qd[:, 0] + h * (qd[:, 0] + qd[:, 1]) * qd[:, 1])
            + g1
        )
        t2 = m12 * qdd[:, 0] + a[2] * qdd[:, 1] + (-h * qd[:, 0] * qd[:, 0] + 0.0 * qd[:, 1]) + g2
        return np.stack([t1, t2], axis=-1)

    def torque(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The patients' joint torques during the control sample at time t [s] [N·m], shape (N, 2) (q, q̇ true)."""
        if batch_kernels.use_kernels():
            return batch_kernels.patient(t, q, qd, *self._kernel_args)
        return self.torque_numpy(t, q, qd)

    def torque_numpy(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``torque`` on numpy (the reference of the compiled kernel)."""
        tau = np.zeros_like(qd)
        if self.active:
            phase = np.mod(self.start_phase + t / self.cycle_time, 1.0)
            q_d, qd_d, qdd_d = self._desired(phase)
            e = q_d[:, 0] - q[:, 0]
            e = np.where(np.abs(e) <= math.pi, e, e - 2 * math.pi * np.round(e / (2 * math.pi)))  # math.remainder
            q_err = np.stack([e, q_d[:, 1] - q[:, 1]], axis=-1)
            pd = self.pd_stiffness[:, None] * q_err + self.pd_damping[:, None] * (qd_d - qd)
            tau_id = self._inverse_dynamics(q_d, qd_d, qdd_d)
            tau = np.where(self.effort[:, None] > 0.0, self.effort[:, None] * (tau_id + pd), 0.0)
            knee = np.where(tau[:, 1] > 0.0, tau[:, 1] * self.knee_strength, tau[:, 1])
            hip = np.where(tau[:, 0] < 0.0, tau[:, 0] * self.hip_strength, tau[:, 0])
            tau = np.stack([hip, knee], axis=-1)
        excess = np.abs(qd) - self.spasticity_threshold[:, None]
        resist = (self.spasticity > 0.0) & (excess > 0.0)
        tau = np.where(resist, tau - self.spasticity * excess * np.copysign(1.0, qd), tau)
        if np.any(self.tremor_amplitude > 0.0):
            w = 2 * math.pi * self.tremor_frequency * t
            tremor = self.tremor_amplitude[:, None] * np.stack([np.sin(w), np.sin(w + 1.3)], axis=-1)
            tau = np.where(self.tremor_amplitude[:, None] > 0.0, tau + tremor, tau)
        return tau - self.passive_damping[:, None] * qd
