"""N legs advanced by one control period in numpy: the reference the compiled plant kernel is checked against.

Classical RK4 with zero-order-hold torque, ``substeps`` steps per period, on
``simulation.joint_acceleration`` (τ = M q̈ + C q̇ + G, docs/formulation.md §Dynamics) over arrays of shape (N,).
"""

from __future__ import annotations

import numpy as np

from exoffc_core.sim.simulation import joint_acceleration


def rk4_steps_numpy(
    theta: np.ndarray, l1: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, period: float, substeps: int
) -> tuple[np.ndarray, np.ndarray]:
    """Advance N legs by one control period [s] under held torques: ``substeps`` RK4 steps each (numpy reference).

    Args:
        theta: True parameters a per leg, shape (N, 8).
        l1: Thigh lengths [m], shape (N,).
        q: Joint angles [rad], shape (N, 2).
        qd: Joint rates [rad/s], shape (N, 2).
        tau: Joint torques held over the period [N·m], shape (N, 2).
        period: Control period T [s].
        substeps: RK4 steps per period (h = T / substeps).

    Returns:
        (q, q̇) after the period, shapes (N, 2).
    """
    # Contiguous columns: numpy's sin and cos run at half speed on strided views.
    a = tuple(np.ascontiguousarray(theta[:, j]) for j in range(8))
    t1, t2 = np.ascontiguousarray(tau[:, 0]), np.ascontiguousarray(tau[:, 1])
    h = period / substeps
    half, sixth = 0.5 * h, h / 6.0
    x = [np.ascontiguousarray(v) for v in (q[:, 0], q[:, 1], qd[:, 0], qd[:, 1])]

    def f(y):
        return (y[2], y[3], *joint_acceleration(a, l1, y[0], y[1], y[2], y[3], t1, t2, xp=np))

    for _ in range(substeps):
        k1 = f(x)
        k2 = f([xi + half * ki for xi, ki in zip(x, k1)])
        k3 = f([xi + half * ki for xi, ki in zip(x, k2)])
        k4 = f([xi + h * ki for xi, ki in zip(x, k3)])
        x = [xi + sixth * (b1 + 2 * b2 + 2 * b3 + b4) for xi, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    return np.stack(x[:2], axis=-1), np.stack(x[2:], axis=-1)
