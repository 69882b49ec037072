"""Two-link leg dynamics τ = M q̈ + C q̇ + G, linear in the 8 parameters a (paper Eq. 2–3, 27).

The equations are docs/formulation.md §Dynamics (paper typos fixed). Every function below takes
the parameter vector ``theta`` (the paper's ``a``) and the thigh length ``l1``, so the same
code evaluates the true plant (theta = a) and the controller's model (theta = â).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from exoffc_core.model import kinematics
from exoffc_core.model.regressor_kernel import regressor_into

N_PARAMS = 8
"""Size of the parameter vector a of Eq. 27."""
PARAMETER_LIMIT = 1e4
"""|a_i| above this is no leg's (a1–a4 [kg·m²] are below 10 for any adult leg, a5–a8 [N·m] below 1000): an
estimate given beyond it (a command's, a preset's) is refused as absurd."""


class LegParams(BaseModel):
    """Physical parameters of the combined human-exoskeleton leg (paper Table 1 defaults)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    thigh_length: float = Field(0.494, gt=0, le=2.0, description="l1 [m]")
    shank_length: float = Field(0.405, gt=0, le=2.0, description="l2 [m]")
    thigh_mass: float = Field(9.954, gt=0, le=200.0, description="m1 [kg]")
    shank_mass: float = Field(5.063, gt=0, le=200.0, description="m2 [kg]")
    thigh_com_along: float = Field(0.202, ge=-2.0, le=2.0, description="p1 [m], COM along the thigh from the hip")
    shank_com_along: float = Field(0.170, ge=-2.0, le=2.0, description="p2 [m], COM along the shank from the knee")
    thigh_com_perp: float = Field(-0.050, ge=-2.0, le=2.0, description="c1 [m], COM perpendicular to the thigh")
    shank_com_perp: float = Field(-0.050, ge=-2.0, le=2.0, description="c2 [m], COM perpendicular to the shank")
    thigh_inertia: float = Field(0.148, gt=0, le=50.0, description="I1 [kg·m²] about the thigh COM")
    shank_inertia: float = Field(0.052, gt=0, le=50.0, description="I2 [kg·m²] about the shank COM")
    gravity: float = Field(9.81, ge=0, le=30.0, description="g [m/s²]")


def parameter_vector(p: LegParams) -> np.ndarray:
    """The 8-vector a of Eq. 27 (docs/formulation.md), shape (8,).

    a1 = m2 p2, a2 = m2 c2, a3 = I2 + m2 lc2², a4 = I1 + I2 + m1 lc1² + m2 lc2² + m2 l1²,
    a5 = m2 g p2, a6 = m2 g c2, a7 = m1 g c1, a8 = m2 g l1 + m1 g p1.
    """
    lc1_sq = p.thigh_com_along**2 + p.thigh_com_perp**2
    lc2_sq = p.shank_com_along**2 + p.shank_com_perp**2
    m1, m2, g, l1 = p.thigh_mass, p.shank_mass, p.gravity, p.thigh_length
    return np.array(
        [
            m2 * p.shank_com_along,
            m2 * p.shank_com_perp,
            p.shank_inertia + m2 * lc2_sq,
            p.thigh_inertia + p.shank_inertia + m1 * lc1_sq + m2 * lc2_sq + m2 * l1**2,
            m2 * g * p.shank_com_along,
            m2 * g * p.shank_com_perp,
            m1 * g * p.thigh_com_perp,
            m2 * g * l1 + m1 * g * p.thigh_com_along,
        ]
    )


def mass_matrix(theta: np.ndarray, l1: float, q: np.ndarray) -> np.ndarray:
    """M(q) [kg·m²], shape (2, 2) (Eq. 2–3)."""
    k = l1 * (theta[0] * math.cos(q[1]) + theta[1] * math.sin(q[1]))
    m12 = theta[2] + k
    return np.array([[theta[3] + 2.0 * k, m12], [m12, theta[2]]])


def coriolis_matrix(theta: np.ndarray, l1: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """C(q, q̇) in Christoffel form (Ṁ − 2C skew) [kg·m²/s], shape (2, 2)."""
    h = l1 * (theta[1] * math.cos(q[1]) - theta[0] * math.sin(q[1]))
    return np.array([[h * qd[1], h * (qd[0] + qd[1])], [-h * qd[0], 0.0]])


def gravity_vector(theta: np.ndarray, q: np.ndarray) -> np.ndarray:
    """G(q) = ∂U/∂q [N·m], shape (2,)."""
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    g2 = -(theta[4] * s12 - theta[5] * c12)
    return np.array([g2 - (theta[7] * math.sin(q[0]) - theta[6] * math.cos(q[0])), g2])


def potential_energy(theta: np.ndarray, q: np.ndarray) -> float:
    """U(q) [J], zero with both COMs at hip height: U = a5 c12 + a6 s12 + a8 c1 + a7 s1."""
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    return float(theta[4] * c12 + theta[5] * s12 + theta[7] * math.cos(q[0]) + theta[6] * math.sin(q[0]))


def kinetic_energy(theta: np.ndarray, l1: float, q: np.ndarray, qd: np.ndarray) -> float:
    """T = ½ q̇ᵀ M q̇ [J]."""
    return float(0.5 * qd @ mass_matrix(theta, l1, q) @ qd)


def regressor(l1: float, q: np.ndarray, qd: np.ndarray, qd_ref: np.ndarray, qdd_ref: np.ndarray) -> np.ndarray:
    """W with W a = M(q) q̈_r + C(q, q̇) q̇_r + G(q) [N·m per unit of a], shape (2, 8).

    The Slotine–Li regressor (``regressor_kernel.regressor_into``): with q̇_r = q̇ and q̈_r = q̈ it
    is the inverse-dynamics regressor; the controller uses it with reference rates (see ``adaptive``).
    """
    W = np.empty((2, N_PARAMS))
    q1, q2 = float(q[0]), float(q[1])
    regressor_into(l1, math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2), math.cos(q1 + q2), math.sin(q1 + q2),
                   float(qd[0]), float(qd[1]), float(qd_ref[0]), float(qd_ref[1]), float(qdd_ref[0]),
                   float(qdd_ref[1]), W)  # fmt: skip
    return W


def forward_dynamics(theta: np.ndarray, l1: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """q̈ = M⁻¹ (τ − C q̇ − G) [rad/s²], shape (2,)."""
    M = mass_matrix(theta, l1, q)
    rhs = tau - coriolis_matrix(theta, l1, q, qd) @ qd - gravity_vector(theta, q)
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    return np.array([M[1, 1] * rhs[0] - M[0, 1] * rhs[1], M[0, 0] * rhs[1] - M[1, 0] * rhs[0]]) / det


def inverse_dynamics(theta: np.ndarray, l1: float, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """τ = M q̈ + C q̇ + G [N·m], shape (2,)."""
    return mass_matrix(theta, l1, q) @ qdd + coriolis_matrix(theta, l1, q, qd) @ qd + gravity_vector(theta, q)


class LegModel:
    """The leg of ``LegParams``: kinematics and dynamics as methods (the public, scriptable face).

    Args:
        params: Physical parameters (Table 1 by default).
    """

    def __init__(self, params: LegParams | None = None) -> None:
        self.params = params if params is not None else LegParams()
        self.l1 = self.params.thigh_length
        self.l2 = self.params.shank_length
        theta = parameter_vector(self.params)
        theta.setflags(write=False)
        self._theta = theta

    @property
    def theta(self) -> np.ndarray:
        """The true parameter vector a of Eq. 27, shape (8,) (read-only)."""
        return self._theta

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) [kg·m²], shape (2, 2)."""
        return mass_matrix(self.theta, self.l1, q)

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q̇) [kg·m²/s], shape (2, 2), Christoffel form."""
        return coriolis_matrix(self.theta, self.l1, q, qd)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q) [N·m], shape (2,)."""
        return gravity_vector(self.theta, q)

    def foot(self, q: np.ndarray) -> np.ndarray:
        """Foot position in frame 0 [m], shape (2,)."""
        return kinematics.foot_position(self.l1, self.l2, q)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q) [m/rad], shape (2, 2)."""
        return kinematics.jacobian(self.l1, self.l2, q)

    def jacobian_dot(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """J̇(q, q̇), shape (2, 2)."""
        return kinematics.jacobian_dot(self.l1, self.l2, q, qd)

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ [rad/s²] under joint torque τ [N·m]."""
        return forward_dynamics(self.theta, self.l1, q, qd, np.asarray(tau, dtype=float))

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """τ [N·m] that produces q̈ at (q, q̇)."""
        return inverse_dynamics(self.theta, self.l1, q, qd, qdd)

    def regressor(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """W(q, q̇, q̈) with W a = τ (inverse dynamics), shape (2, 8)."""
        return regressor(self.l1, q, qd, qd, qdd)

    def kinetic_energy(self, q: np.ndarray, qd: np.ndarray) -> float:
        """T [J]."""
        return kinetic_energy(self.theta, self.l1, q, qd)

    def potential_energy(self, q: np.ndarray) -> float:
        """U [J] (zero with both COMs at hip height)."""
        return potential_energy(self.theta, q)
