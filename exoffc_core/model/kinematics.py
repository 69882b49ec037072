"""Planar two-link kinematics of the leg: foot position, J and J̇ (docs/formulation.md §Conventions, Eq. 4).

Only the thigh and shank lengths l1, l2 [m] enter: these are the measured quantities.
Angles follow ``conventions``: clockwise positive from the upward vertical.
"""

from __future__ import annotations

import math

import numpy as np

from exoffc_core.model.kinematics_kernel import foot_xy, jacobian_entries


def foot_position(l1: float, l2: float, q: np.ndarray) -> np.ndarray:
    """Foot (distal end of the shank) in frame 0 [m], shape (2,).

    x = l1 sin q1 + l2 sin(q1+q2),  y = l1 cos q1 + l2 cos(q1+q2).
    """
    return np.array(foot_xy(float(l1), float(l2), float(q[0]), float(q[1])))


def knee_position(l1: float, q: np.ndarray) -> np.ndarray:
    """Knee in frame 0 [m]: l1 (sin q1, cos q1). q of shape (2,) gives (2,); (N, 2) gives (N, 2)."""
    q1 = np.asarray(q, dtype=float)[..., 0]
    return np.stack([l1 * np.sin(q1), l1 * np.cos(q1)], axis=-1)


def jacobian(l1: float, l2: float, q: np.ndarray) -> np.ndarray:
    """J = ∂x/∂q [m/rad], shape (2, 2); det J = −l1 l2 sin q2."""
    j00, j01, j10, j11 = jacobian_entries(float(l1), float(l2), float(q[0]), float(q[1]))
    return np.array([[j00, j01], [j10, j11]])


def jacobian_dot(l1: float, l2: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """J̇ = dJ/dt [m/(rad·s)], shape (2, 2)."""
    c1, s1 = math.cos(q[0]), math.sin(q[0])
    c12, s12 = math.cos(q[0] + q[1]), math.sin(q[0] + q[1])
    w1, w12 = qd[0], qd[0] + qd[1]
    return np.array(
        [
            [-l1 * s1 * w1 - l2 * s12 * w12, -l2 * s12 * w12],
            [-l1 * c1 * w1 - l2 * c12 * w12, -l2 * c12 * w12],
        ]
    )


def inverse_kinematics(l1: float, l2: float, xy: np.ndarray) -> np.ndarray:
    """Joint angles (q1, q2) [rad] with q2 ≥ 0 (knee flexed) that put the foot at ``xy``.

    Vectorized over leading axes: ``xy`` shape (..., 2) gives (..., 2). Points out of reach
    are projected onto the reachable annulus (q2 = 0 or π).
    """
    xy = np.asarray(xy, dtype=float)
    r2 = np.sum(xy**2, axis=-1)
    cos_q2 = np.clip((r2 - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0)
    q2 = np.arccos(cos_q2)
    # The foot direction from the hip is at angle atan2(x, y) (clockwise from +y); the
    # shank bends it back by the angle the triangle makes at the hip.
    hip_to_foot = np.arctan2(xy[..., 0], xy[..., 1])
    offset = np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    q1 = np.mod(hip_to_foot - offset, 2 * np.pi)
    return np.stack([q1, q2], axis=-1)
