"""N simulated legs at once: the plant of ``SimulatedLeg`` (leg and patient) and the q̇ estimator, per leg.

The plant is ``sim.plant_kernels``, the one implementation the single-leg loop runs too, compiled
as a loop over legs (``batch.kernels``): ``rk4_steps`` is ``plant_kernels.rk4_period`` for every
leg, ``plant_period`` is one control period (the patient's torque at its start, held, then RK4:
``SimulatedLeg.apply``). ``BatchPatient`` holds the patients as ``PatientArrays``.
``BatchVelocity`` is ``velocity.VelocityEstimator`` per leg (``velocity_kernel.estimate_rate``).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np

from exoffc_core.batch import kernels as batch_kernels
from exoffc_core.control.velocity import VelocityEstimator
from exoffc_core.control.velocity_kernel import RATE_STATE
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.sim.patient import PatientModel, gait_table
from exoffc_core.sim.plant_kernels import patient_arrays


def rk4_steps(
    theta: np.ndarray, l1: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, period: float, substeps: int
) -> tuple[np.ndarray, np.ndarray]:
    """Advance N legs by one control period [s] under held torques: ``substeps`` RK4 steps each.

    Args:
        theta: Parameters a per leg, shape (N, 8).
        l1: Thigh lengths [m], shape (N,).
        q: Joint angles [rad], shape (N, 2).
        qd: Joint rates [rad/s], shape (N, 2).
        tau: Torques held over the period [N·m], shape (N, 2).
        period: T [s].
        substeps: RK4 steps per period.

    Returns:
        (q, q̇) after the period, shapes (N, 2).
    """
    return batch_kernels.rk4(theta, l1, q, qd, tau, period, substeps)


def plant_period(
    patient: BatchPatient, t: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, period: float, substeps: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One control period of N legs (``SimulatedLeg.apply``): the patients' torques at its start, held, then
    RK4 under τ + τ_patient.

    Args:
        patient: The legs' patients (their true parameters a and thigh lengths among them).
        t: Time at the period's start [s].
        q: Joint angles [rad], shape (N, 2).
        qd: Joint rates [rad/s], shape (N, 2) (true, not estimated).
        tau: The controller's torques held over the period [N·m], shape (N, 2).
        period: T [s].
        substeps: RK4 steps per period.

    Returns:
        (q, q̇) after the period and τ_patient over it [N·m], shapes (N, 2).
    """
    return batch_kernels.plant(t, q, qd, tau, period, substeps, patient.arrays)


class BatchVelocity:
    """``VelocityEstimator`` for N legs (the same α, the same first sample: q̇ = 0, the same compiled step).

    Args:
        n_legs: N.
        period: Sample period T [s].
        cutoff_hz: Low-pass cutoff f_c [Hz].
    """

    def __init__(self, n_legs: int, period: float, cutoff_hz: float = 200.0) -> None:
        self.alpha = VelocityEstimator(period, cutoff_hz).alpha  # validates, and one formula for α
        self.period = period
        self.state = np.zeros((n_legs, RATE_STATE))
        """Each leg's estimator state (``velocity_kernel``), one row per leg."""

    def update(self, q: np.ndarray) -> np.ndarray:
        """Feed one sample of angles [rad], shape (N, 2); returns the rate estimates [rad/s], shape (N, 2)."""
        return batch_kernels.rate(self.state, q, self.period, self.alpha)


class BatchPatient:
    """``patient.SimulatedPatient.torque`` for N legs (no torque noise: refused by ``LegBatch``).

    Args:
        patients: The patient models, one per leg.
        paths: The legs' paths (the desired gait q_d is built from each; legs sharing a path share its table).
        theta: True parameters a per leg, shape (N, 8).
        l1: Thigh lengths [m], shape (N,).
        start_phase: Gait phase of each patient's clock at t = 0, shape (N,).
        default_cycle_time: T_cycle [s] per leg where the model gives none, shape (N,).
    """

    def __init__(self, patients: Sequence[PatientModel], paths: Sequence[GaitPath], theta: np.ndarray,
                 l1: np.ndarray, start_phase: np.ndarray, default_cycle_time: np.ndarray) -> None:  # fmt: skip
        cycle_time = np.array([p.cycle_time or c for p, c in zip(patients, default_cycle_time)])
        tables, which = [], np.zeros(len(patients), np.int64)
        if any(p.effort > 0.0 for p in patients):
            unique = {id(p): p for p in paths}
            slot = {key: u for u, key in enumerate(unique)}
            tables = [gait_table(p) for p in unique.values()]
            which = np.array([slot[id(p)] for p in paths], dtype=np.int64)
        self.arrays = patient_arrays(patients, tables, which, theta, l1, start_phase, cycle_time)
        """What the compiled plant reads (``PatientArrays``)."""

    def fresh(self) -> BatchPatient:
        """This batch's patients with their clocks at the start phases: a run's own copy of the one state the
        patients have (an entrained clock; the tables and settings are shared)."""
        out = copy.copy(self)
        out.arrays = self.arrays._replace(clock=np.ascontiguousarray(self.arrays.start_phase % 1.0))
        return out

    def torque(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The patients' joint torques during the control sample at time t [s] [N·m], shape (N, 2) (q, q̇ true)."""
        return batch_kernels.patient(t, q, qd, self.arrays)
