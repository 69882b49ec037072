"""The leg's forward kinematics and J as compiled scalar functions (``kinematics`` wraps them for arrays).

Conventions as in ``kinematics``: angles clockwise from the upward vertical, the foot at
x = l1 sin q1 + l2 sin(q1+q2), y = l1 cos q1 + l2 cos(q1+q2) [m].
"""

from __future__ import annotations

import math

from exoffc_core.jit import njit


@njit
def foot_xy(l1, l2, q1, q2):
    """The foot (x, y) [m] at joint angles (q1, q2) [rad]."""
    q12 = q1 + q2
    return l1 * math.sin(q1) + l2 * math.sin(q12), l1 * math.cos(q1) + l2 * math.cos(q12)


@njit
def jacobian_entries(l1, l2, q1, q2):
    """J = ∂x/∂q [m/rad] as (J00, J01, J10, J11); det J = −l1 l2 sin q2."""
    c1, s1 = math.cos(q1), math.sin(q1)
    c12, s12 = math.cos(q1 + q2), math.sin(q1 + q2)
    return l1 * c1 + l2 * c12, l2 * c12, -l1 * s1 - l2 * s12, -l2 * s12


@njit
def joint_torque_of_force(l1, l2, q1, q2, fx, fy):
    """τ = Jᵀ f [N·m] of a force (fx, fy) [N] at the foot."""
    j00, j01, j10, j11 = jacobian_entries(l1, l2, q1, q2)
    return j00 * fx + j10 * fy, j01 * fx + j11 * fy
