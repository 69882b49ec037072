"""Frames, signs and angle conventions, stated once (docs/formulation.md §Conventions).

- Sagittal plane, hip fixed at the origin of frame 0, **x forward, y up**, SI units.
- Angles are **clockwise positive** seen with x to the right and y up; a direction at
  angle θ is the unit vector ``(sin θ, cos θ)``.
- ``q1``: thigh angle from the **upward** vertical (q1 = π: thigh hanging straight down).
- ``q2``: knee angle relative to the thigh (q2 = 0: straight leg, a singularity of J;
  q2 > 0 is knee flexion).
- From clinical gait angles (thigh flexion from the vertical θh, knee flexion θk):
  ``q1 = π − θh``, ``q2 = θk``.
- Path frame O_p at the closest path point P_d: ``t̂`` the unit tangent in the direction of
  increasing gait phase, ``n̂ = (t_y, −t_x)`` (t̂ turned clockwise by 90°), ``R_0p = [t̂ n̂]``
  maps O_p components to frame 0. Signed distance ``d = n̂·(P − P_d)``. With the normative
  data the loop runs clockwise, so n̂ points into the loop and d > 0 means inside.
- Curvature κ is signed with n̂: ``dt̂/ds = κ n̂`` (s arc length), so κ > 0 where the
  path turns clockwise.

- The model is one sagittal leg; ``LegSide`` names the one the device drives (presets, the exports' names).

Suffixes: ``_0`` frame 0, ``_p`` frame O_p; ``_deg`` degrees (only at file and GUI edges).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

LegSide = Literal["right", "left"]
LEG_SIDES: tuple[LegSide, ...] = ("right", "left")


def direction(angle: float) -> np.ndarray:
    """Unit vector at clockwise angle ``angle`` [rad] from +y: ``(sin θ, cos θ)``."""
    return np.array([np.sin(angle), np.cos(angle)])


def joint_angles_from_clinical(thigh_flexion: np.ndarray, knee_flexion: np.ndarray) -> np.ndarray:
    """(q1, q2) [rad] from thigh flexion from the vertical and knee flexion [rad].

    Returns an array of shape (..., 2).
    """
    return np.stack([np.pi - np.asarray(thigh_flexion), np.asarray(knee_flexion)], axis=-1)


def normal_from_tangent(t_0: np.ndarray) -> np.ndarray:
    """n̂ = t̂ turned clockwise by 90°: ``(t_y, −t_x)``."""
    return np.array([t_0[1], -t_0[0]])


def rotation_0p(t_0: np.ndarray) -> np.ndarray:
    """R_0p = [t̂ n̂] (columns): maps O_p components (tangential, normal) to frame 0."""
    return np.array([[t_0[0], t_0[1]], [t_0[1], -t_0[0]]])
