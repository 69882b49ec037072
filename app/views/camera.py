"""Where each browser's camera starts: the leg framed in the part of the window the control panel leaves free.

The camera sits on −y looking along +y (the sagittal plane faces it, walking goes to the right), up +z. viser's
panel floats over the right of the window, ``PANEL_PX`` wide (the theme's ``control_width="large"``: 24 em of
16 px, and its margin): the camera looks at a point right of the leg by half the panel's width, so the leg's
box sits in the middle of the free part, and backs off until the box fits it with ``MARGIN`` to spare. A
window too narrow for that (the panel then covers most of it, or viser lays it out below) is framed whole.
Pinhole model: a vertical field of view ``fov`` [rad], f = height / (2 tan(fov / 2)) pixels per unit of
depth-normalised length.
"""

from __future__ import annotations

import math

import numpy as np

PANEL_PX = 24 * 16 + 24
"""Width of viser's floating control panel (``control_width="large"``) with its margin [px]."""
MARGIN = 1.3
"""The leg's box fills at most 1/MARGIN of the free part's width and of the window's height."""
MIN_FREE_FRACTION = 0.45
"""Below this fraction of the window left free, the panel is not framed around."""
DEFAULT_WINDOW = (1500, 950)
"""The window the server's initial camera is framed for (each browser is framed again for its own)."""
DEFAULT_FOV = math.radians(75.0)
"""viser's default vertical field of view."""


def free_width(width_px: int) -> int:
    """The width [px] of the part of the window the panel leaves free (the whole window when too narrow)."""
    free = width_px - PANEL_PX
    return free if free >= MIN_FREE_FRACTION * width_px else width_px


def framing(width_px: int, height_px: int, fov: float,
            box: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(camera position, look-at point), world [m], that frame ``box`` = (x_min, x_max, z_min, z_max) of the leg's
    plane (y = 0) in the free part of a ``width_px`` × ``height_px`` window."""
    x0, x1, z0, z1 = box
    t = math.tan(fov / 2.0)
    free = free_width(width_px)
    distance = max(MARGIN * (z1 - z0) / (2.0 * t), MARGIN * (x1 - x0) * height_px / (2.0 * t * free))
    px_per_m = height_px / (2.0 * distance * t)
    shift = (width_px - free) / 2.0 / px_per_m
    cx, cz = 0.5 * (x0 + x1) + shift, 0.5 * (z0 + z1)
    return np.array([cx, -distance, cz]), np.array([cx, 0.0, cz])


def project(point: np.ndarray, position: np.ndarray, look_at: np.ndarray, fov: float, width_px: int,
            height_px: int) -> tuple[float, float]:  # fmt: skip
    """Pixel (column, row from the top) of world ``point`` for a camera at ``position`` looking along +y at
    ``look_at`` (the camera ``framing`` gives), up +z."""
    p, c = np.asarray(point, dtype=float), np.asarray(position, dtype=float)
    depth = p[1] - c[1]
    f = height_px / (2.0 * math.tan(fov / 2.0))
    return width_px / 2.0 + f * (p[0] - look_at[0]) / depth, height_px / 2.0 - f * (p[2] - look_at[2]) / depth


def leg_box(path_points: np.ndarray, top: float) -> tuple[float, float, float, float]:
    """(x_min, x_max, z_min, z_max) [m] of what the camera frames: the foot's path (and the hip at x = 0) below
    ``top`` [m] (the pelvis's top)."""
    pts = np.asarray(path_points, dtype=float)
    return min(float(pts[:, 0].min()), 0.0), max(float(pts[:, 0].max()), 0.0), float(pts[:, 1].min()) - 0.05, top
