"""How the scene draws the exoskeleton around the leg, as plain numbers: its actuators' look, the ground, the pelvis.

No viser here (``scene`` builds the nodes). The robot is drawn on the leg's side nearest the camera (world −y):
a link beside each segment, a cuff strapped round each segment, and an actuator at hip and knee whose axis is
the joint's (world y). An actuator's size and colour show the torque it applies against the torque limit:
grey and its base size at zero, orange at half the limit, red and ``MAX_GROWTH`` × the base size at the limit.
"""

from __future__ import annotations

import math

import numpy as np

EXO_SIDE_Y = -0.065
"""World y of the robot's links and actuators [m]: in front of the leg, as the camera on −y sees it."""
ACTUATOR_RADIUS = 0.04
ACTUATOR_LENGTH = 0.035
MAX_GROWTH = 1.8
"""An actuator at the torque limit is drawn this × its base size."""
IDLE_COLOR = (150, 155, 165)
HALF_COLOR = (245, 150, 20)
FULL_COLOR = (210, 30, 30)
CUFF_COLOR = (40, 70, 120)
LINK_COLOR = (120, 125, 135)
PELVIS_COLOR = (175, 165, 150)
GROUND_COLOR = (90, 80, 70)
FOOT_RADIUS = 0.035
"""The foot sphere's radius [m] (the ground line touches it at the path's lowest point)."""
ACTUATOR_LEGEND = (
    "**Actuators** (hip, knee): size and colour show |τ| — grey at 0, orange at half the torque limit, "
    "red and larger at the limit; the number beside each is τ [N·m]."
)


def torque_fraction(tau: float, limit: float) -> float:
    """|τ| / limit in [0, 1] (0 when either is not finite or the limit is not positive)."""
    if not (math.isfinite(tau) and math.isfinite(limit) and limit > 0.0):
        return 0.0
    return min(1.0, abs(tau) / limit)


def actuator_look(tau: float, limit: float) -> tuple[float, tuple[int, int, int]]:
    """(scale, RGB colour) of an actuator applying ``tau`` [N·m] under ``limit`` [N·m]."""
    f = torque_fraction(tau, limit)
    if f <= 0.5:
        a, b, u = IDLE_COLOR, HALF_COLOR, f / 0.5
    else:
        a, b, u = HALF_COLOR, FULL_COLOR, (f - 0.5) / 0.5
    color = tuple(int(round(x + (y - x) * u)) for x, y in zip(a, b))
    return 1.0 + (MAX_GROWTH - 1.0) * f, color  # type: ignore[return-value]  # three ints by construction


def ground_line(path_points: np.ndarray, margin: float = 0.35) -> np.ndarray:
    """The ground under the foot's lowest point: one world segment, shape (1, 2, 3), at the path's lowest height
    less the foot's radius, spanning the path's stride with ``margin`` [m] each side (at y = 0, the leg's plane)."""
    pts = np.asarray(path_points, dtype=float)
    z = float(pts[:, 1].min()) - FOOT_RADIUS
    x0, x1 = float(pts[:, 0].min()) - margin, float(pts[:, 0].max()) + margin
    return np.array([[[x0, 0.0, z], [x1, 0.0, z]]])


def pelvis_box(thigh_length: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(centre, dimensions) of the pelvis [m], world: a block above the hip, sized with the thigh."""
    w = 0.36 * thigh_length
    return (0.0, 0.08, 0.45 * w), (0.8 * w, 0.22, 0.9 * w)
