"""What walking the reference at a cadence asks of the actuators: the joint torques of the path itself.

A foot that follows the path exactly at the natural speed profile, σ̇ = c(σ) = f g(σ) (``speed_profile``), has
velocity Ṗ = C'(σ) c and acceleration P̈ = C''(σ) c² + C'(σ) c c'(σ), c' = f g'(σ): the centripetal demand
c² κ and the tangential one c c'. In joint space (knee flexed, ``inverse_kinematics``) q̇ = J⁻¹ Ṗ and
q̈ = J⁻¹ (P̈ − J̇ q̇), and the torque is the leg's inverse dynamics, τ = W(q, q̇, q̇, q̈) a (``leg_model.regressor``:
M q̈ + C q̇ + G, linear in the parameters a, so the estimate â serves as well as the true a).

Since q̇ ∝ f and q̈ ∝ f², τ(σ; f) = f² I(σ) + G(σ) exactly, I the inertial torque at one cycle per second and G
gravity: the demand at any cadence follows from one pass, and so does the highest cadence whose reference stays
within a torque limit. It is the demand of the reference, not of the loop: the field's tracking forces come on top,
and a foot that cuts the tight turn by a millimetre asks less (docs/path.md §What the cadence asks).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from exoffc_core.errors import InvalidParameter
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.kinematics import inverse_kinematics, jacobian, jacobian_dot
from exoffc_core.model.leg_model import regressor

SAMPLES = 3000
"""Points along the path by default (0.5 mm apart on a 1.5 m loop: the whole step's tightest turn has a 6.7 mm radius,
and the peak torque from them is within 0.2 % of the one walked in time, ``tests/model/test_reference_demand.py``)."""


@dataclasses.dataclass(frozen=True)
class ReferenceTorques:
    """The reference's joint torques split by how they scale with the cadence: τ(σ; f) = f² inertial + gravity."""

    s: np.ndarray
    """σ [m] of the samples, shape (n,)."""
    gait_phase: np.ndarray
    """Gait phase of each sample, shape (n,)."""
    inertial: np.ndarray
    """[N·m] (hip, knee) at one gait cycle per second, shape (n, 2): M q̈ + C q̇."""
    gravity: np.ndarray
    """[N·m] (hip, knee), shape (n, 2): G(q)."""
    centripetal: np.ndarray
    """c² κ [m/s²] at one cycle per second, shape (n,): the foot's acceleration normal to the path."""

    def torque(self, cadence: float) -> np.ndarray:
        """τ [N·m] (hip, knee) at each sample walking ``cadence`` gait cycles per second, shape (n, 2)."""
        return cadence**2 * self.inertial + self.gravity

    def peak(self, cadence: float) -> tuple[float, float]:
        """max |τ| [N·m] over the loop, (hip, knee), at ``cadence`` [cycles/s]."""
        hip, knee = np.max(np.abs(self.torque(cadence)), axis=0)
        return float(hip), float(knee)

    def highest_cadence(self, torque_limit: float | tuple[float, float]) -> float:
        """The largest cadence [cycles/s] at which |τ| ≤ ``torque_limit`` [N·m] (one for both joints, or (hip,
        knee)) all round the loop: for each sample and joint, |f² I + G| ≤ limit bounds f²; the least bound holds
        for all. 0 when gravity alone reaches the limit somewhere."""
        limit = np.broadcast_to(np.asarray(torque_limit, dtype=float), (2,))
        if not np.all((limit > 0.0) & np.isfinite(limit)):
            raise InvalidParameter(f"torque_limit must be positive and finite, got {torque_limit!r}")
        if np.any(np.max(np.abs(self.gravity), axis=0) >= limit):
            return 0.0
        room = np.where(self.inertial > 0.0, limit - self.gravity, limit + self.gravity)
        with np.errstate(divide="ignore"):
            bound = np.where(self.inertial != 0.0, room / np.abs(self.inertial), np.inf)
        return float(math.sqrt(np.min(bound)))


def reference_torques(path: GaitPath, a: np.ndarray, s: np.ndarray | None = None) -> ReferenceTorques:
    """The torques of walking ``path`` at its natural speed profile for a leg of parameters ``a`` (8,) (module
    docstring), at the path points σ = ``s`` [m] (None: ``SAMPLES`` evenly round the loop); ``path`` carries the
    thigh and shank lengths."""
    s = np.linspace(0.0, path.length, SAMPLES, endpoint=False) if s is None else np.asarray(s, dtype=float)
    if s.ndim != 1 or len(s) == 0 or not np.all(np.isfinite(s)):
        raise InvalidParameter("s: a non-empty, finite 1-D array of path points σ [m] needed")
    a = np.asarray(a, dtype=float)
    if a.shape != (8,) or not np.all(np.isfinite(a)):
        raise InvalidParameter(f"a: 8 finite leg parameters needed, got shape {a.shape}")
    l1, l2 = path.l1, path.l2
    samples = len(s)
    inertial, gravity = np.empty((samples, 2)), np.empty((samples, 2))
    centripetal = np.empty(samples)
    zero = np.zeros(2)
    for i, si in enumerate(s):
        x, y, dx, dy, ddx, ddy = path.evaluate(si)
        g, dg = path.speed_shape(si)  # at one cycle per second: c = g, c' = g'
        velocity = np.array([dx, dy]) * g
        acceleration = np.array([ddx, ddy]) * g * g + np.array([dx, dy]) * g * dg
        q = inverse_kinematics(l1, l2, np.array([x, y]))
        jac = jacobian(l1, l2, q)
        qd = np.linalg.solve(jac, velocity)
        qdd = np.linalg.solve(jac, acceleration - jacobian_dot(l1, l2, q, qd) @ qd)
        gravity[i] = regressor(l1, q, zero, zero, zero) @ a
        inertial[i] = regressor(l1, q, qd, qd, qdd) @ a - gravity[i]
        centripetal[i] = path.centripetal(si)
    phase = np.array([path.gait_phase(si) for si in s])
    return ReferenceTorques(s, phase, inertial, gravity, centripetal)
