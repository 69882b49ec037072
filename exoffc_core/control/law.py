"""The adaptive assist-as-needed force-field controller (paper Eq. 19–36; docs/formulation.md §Control and adaptation).

One pure control law, ``control_law``: (state, phase guess, â, settings) → output. The
sampled loop (``AdaptiveFFC.step``) and the continuous-time ODE both call it; in the ODE the
phase σ and â are states, so nothing here depends on a previous call.

In joint space the regressor of Eq. 27 is Y = Rᵀ J⁻ᵀ W(q, q̇, q̇_r, q̈_r), where W is the
Slotine–Li regressor of the leg (``leg_model.regressor``) at the reference rates

    q̇_r = J⁻¹ c t̂,    q̈_r = J⁻¹ (ω c n̂ − J̇ q̇_r),    ω = κ v_t / (1 − κ d),

because H_p [c, 0] = Rᵀ H_x R [c, 0] + A Ω [c, 0] = Rᵀ J⁻ᵀ (M q̈_r + C q̇_r) and G_p = Rᵀ J⁻ᵀ G.
The term ω c n̂ is the exact rotating-frame term A Ω; ``exact_frame=False`` drops it (the paper's
Ω = 0). The torque τ = Jᵀ R (Y â + F_total) = W â + Jᵀ R F_total needs no J⁻ᵀ.

**Near the knee singularity** (q2 → 0, det J = −l1 l2 sin q2 → 0), J⁻¹ grows without bound.
Below |sin q2| = sin(SINGULAR_FULL) the reference rates fade smoothly (factor β), reaching zero
at sin(SINGULAR_ZERO); adaptation is scaled by the same β, so it freezes there. The field
Jᵀ R F_total and the gravity compensation W_G â stay on: they need no inverse.

**The knee guard.** A task-space law is blind to the elbow posture: where the path passes
within millimetres of full reach (mid-stance: 3.7 mm on the default reference), an outward
error straightens the leg and momentum carries the knee through q2 = 0 into the mirrored,
hyperextended posture, which reaches the same foot points. Below SINGULAR_FULL the law adds a
joint-space knee torque that flexes the knee back, K (q2_g − q2) − D q̇2 (``knee_guard``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np

from exoffc_core.control.force_field import force_field
from exoffc_core.control.gains import FieldGains
from exoffc_core.errors import InvalidParameter
from exoffc_core.model import kinematics
from exoffc_core.model.gait_path import MIN_FOCUS, GaitPath, PathProjection
from exoffc_core.model.leg_model import regressor

Mode = Literal["adaptive", "known", "field_only", "none"]
CONTROL_MODES: tuple[str, ...] = ("adaptive", "known", "field_only", "none")

SINGULAR_FULL = math.radians(6.0)
"""Knee angle [rad] above which the task-space terms act fully."""
SINGULAR_ZERO = math.radians(3.0)
"""Knee angle [rad] below which the task-space terms and adaptation are off."""
KNEE_GUARD_STIFFNESS = 300.0
"""[N·m/rad]: flexing knee torque per radian of extension below SINGULAR_FULL."""
KNEE_GUARD_DAMPING = 10.0
"""[N·m·s/rad]: knee damping inside the guard zone (ramped in over its first degree)."""


@dataclasses.dataclass(frozen=True, slots=True)
class ControlSettings:
    """Everything the control law needs besides the state: the path, the gains and the mode."""

    path: GaitPath
    gains: FieldGains
    mode: Mode = "adaptive"
    exact_frame: bool = True
    """Use the exact rotating-frame H_p (True) or the paper's Ω = 0 form (False)."""
    field_scale: float = 1.0
    """Assistance level applied to F_total, in [0, 1]."""
    compensation_scale: float = 1.0
    """Level applied to the model compensation Y â, in [0, 1]."""
    adapt: bool = True
    """False freezes adaptation (paused, frozen by the user, torque limited)."""
    max_phase_step: float = 0.01
    """Bound on |Δσ| [m] between the phase guess and the projection."""
    blend_from: FieldGains | None = None
    """During a ramp that changes n (``ramp.GainRamp``): the old set, whose field force is blended in."""
    blend: float = 1.0
    """Weight of ``gains``' field force in that blend, in [0, 1] (the old set gets 1 − blend)."""

    def __post_init__(self) -> None:
        for name in ("field_scale", "compensation_scale"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise InvalidParameter(f"{name} must be in [0, 1], got {v!r}")


@dataclasses.dataclass(frozen=True, slots=True)
class ControlOutput:
    """One evaluation of the control law."""

    tau: np.ndarray
    """Joint torque command τ = Jᵀ R F [N·m], shape (2,)."""
    a_hat_dot: np.ndarray
    """â̇ = −P Yᵀ p (Eq. 33), zero when adaptation is off, shape (8,)."""
    projection: PathProjection
    """P_d, σ, t̂, n̂, d, κ."""
    s_dot: float
    """Phase rate σ̇ = v_t / (|C'| (1 − κ d)) [m/s]."""
    foot: np.ndarray
    """Foot P in frame 0 [m], shape (2,)."""
    v_m: np.ndarray
    """Foot velocity in O_p, (v_t, v_n) [m/s], shape (2,)."""
    F_total: np.ndarray
    """Field force in O_p (after the assistance level) [N], shape (2,)."""
    F: np.ndarray
    """Total task force in O_p, Y â + F_total [N], shape (2,)."""
    Y: np.ndarray
    """Regressor Y (Eq. 26) at this state, shape (2, 8) (zero rows where faded out)."""
    beta: float
    """Singularity fade factor in [0, 1]."""
    tau_knee_guard: float
    """Knee-guard torque included in τ[1] [N·m] (0 unless q2 < 6°)."""


def singularity_fade(q2: float) -> float:
    """β: 1 for |sin q2| ≥ sin 6°, 0 for ≤ sin 3°, a smoothstep between."""
    s = abs(math.sin(q2))
    lo, hi = math.sin(SINGULAR_ZERO), math.sin(SINGULAR_FULL)
    if s >= hi:
        return 1.0
    if s <= lo:
        return 0.0
    x = (s - lo) / (hi - lo)
    return x * x * (3.0 - 2.0 * x)


def knee_guard(q2: float, q2_dot: float) -> float:
    """Knee torque [N·m] that keeps the knee out of hyperextension (zero for q2 ≥ SINGULAR_FULL).

    K·e − D·q̇2·min(1, e / 1°) with e = SINGULAR_FULL − q2 > 0: continuous in q2 and q̇2.
    """
    e = SINGULAR_FULL - q2
    if e <= 0.0:
        return 0.0
    return KNEE_GUARD_STIFFNESS * e - KNEE_GUARD_DAMPING * q2_dot * min(1.0, e / math.radians(1.0))


def reference_rates(
    l1: float,
    l2: float,
    q: np.ndarray,
    qd: np.ndarray,
    pr: PathProjection,
    c: float,
    omega: float,
    J: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """q̇_r = J⁻¹ c t̂ and q̈_r = J⁻¹ (ω c n̂ − J̇ q̇_r) (requires sin q2 ≠ 0); J may be passed in if known."""
    if J is None:
        J = kinematics.jacobian(l1, l2, q)
    Jd = kinematics.jacobian_dot(l1, l2, q, qd)
    qd_r = np.linalg.solve(J, c * pr.t)
    qdd_r = np.linalg.solve(J, omega * c * pr.n - Jd @ qd_r)
    return qd_r, qdd_r


def path_regressor(
    l1: float, l2: float, q: np.ndarray, qd: np.ndarray, pr: PathProjection, c: float, omega: float
) -> np.ndarray:
    """Y with Y a = H_p [c, 0] + G_p (Eq. 26–27, exact H_p when ω ≠ 0), shape (2, 8)."""
    J = kinematics.jacobian(l1, l2, q)
    qd_r, qdd_r = reference_rates(l1, l2, q, qd, pr, c, omega, J)
    W = regressor(l1, q, qd, qd_r, qdd_r)
    R = np.column_stack([pr.t, pr.n])
    return R.T @ np.linalg.solve(J.T, W)


def adaptation_rate(Y: np.ndarray, p: np.ndarray, gains: FieldGains) -> np.ndarray:
    """â̇ = −P Yᵀ p (Eq. 33), with the dead zone and the error gate on |p| of the gain set.

    Dead zone: no adaptation while |p| ≤ dz, and p scaled by (1 − dz/|p|) above it (continuous
    in p). Error gate: no adaptation while |p| > gate (large transients such as the initial
    approach to the path, where p reflects the field's pull rather than model error).
    """
    ad = gains.adaptation
    dz = ad.dead_zone
    norm = math.hypot(p[0], p[1])
    if norm <= dz or (ad.error_gate is not None and norm > ad.error_gate):
        return np.zeros(8)
    scale = 1.0 - dz / norm if dz > 0.0 else 1.0
    return -(ad.P @ (Y.T @ p)) * scale


def project_rate_to_bounds(a_hat: np.ndarray, a_hat_dot: np.ndarray, gains: FieldGains) -> np.ndarray:
    """Projection of â̇ onto the box of the gain set: components pushing out at a bound are zeroed."""
    ad = gains.adaptation
    if ad.lower_bound is None or ad.upper_bound is None:
        return a_hat_dot
    lo, hi = np.asarray(ad.lower_bound), np.asarray(ad.upper_bound)
    out = a_hat_dot.copy()
    out[(a_hat <= lo) & (out < 0)] = 0.0
    out[(a_hat >= hi) & (out > 0)] = 0.0
    return out


def control_law(
    q: np.ndarray, qd: np.ndarray, s_guess: float | None, a_hat: np.ndarray, settings: ControlSettings
) -> ControlOutput:
    """The controller, Eq. 19–36 (docs/formulation.md): F = Y â + F_total, τ = Jᵀ R F, â̇ = −P Yᵀ p.

    Args:
        q: Joint angles [rad], shape (2,).
        qd: Joint rates [rad/s], shape (2,).
        s_guess: Phase σ [m] to continue from (None: global projection, e.g. at start).
        a_hat: Parameter estimate â (Eq. 27 units), shape (8,). For mode "known", pass a.
        settings: Path, gains, mode and levels.

    Returns:
        The torque, â̇, projection and the intermediate task-space quantities.
    """
    path, gains = settings.path, settings.gains
    l1, l2 = path.l1, path.l2
    J = kinematics.jacobian(l1, l2, q)
    foot = kinematics.foot_position(l1, l2, q)
    xd = J @ qd
    pr = path.project(foot) if s_guess is None else path.track(foot, s_guess, settings.max_phase_step)
    v_m = np.array([pr.t @ xd, pr.n @ xd])
    kappa = min(max(pr.kappa, -gains.curvature_cap), gains.curvature_cap)
    focus = max(1.0 - kappa * pr.d, MIN_FOCUS)
    s_dot = v_m[0] / (pr.speed * max(1.0 - pr.kappa * pr.d, MIN_FOCUS))
    omega = kappa * v_m[0] / focus if settings.exact_frame else 0.0
    zero2 = np.zeros(2)
    if settings.mode == "none":
        return ControlOutput(zero2, np.zeros(8), pr, s_dot, foot, v_m, zero2, zero2, np.zeros((2, 8)), 0.0, 0.0)

    F_total = settings.field_scale * force_field(pr.d, v_m, gains)
    if settings.blend_from is not None and settings.blend < 1.0:
        w = settings.blend
        F_total = w * F_total + (1.0 - w) * settings.field_scale * force_field(pr.d, v_m, settings.blend_from)
    R = np.column_stack([pr.t, pr.n])
    tau_field = J.T @ (R @ F_total)
    beta = singularity_fade(q[1])
    c = gains.free_speed
    compensate = settings.mode in ("adaptive", "known") and settings.compensation_scale > 0.0
    if beta > 0.0:
        qd_r, qdd_r = reference_rates(l1, l2, q, qd, pr, c, omega, J)
        W = regressor(l1, q, qd, beta * qd_r, beta * qdd_r)
        Y = R.T @ np.linalg.solve(J.T, W)
    else:
        W = regressor(l1, q, qd, zero2, zero2)
        Y = np.zeros((2, 8))
    if compensate:
        tau_comp = settings.compensation_scale * (W @ a_hat)
        F = settings.compensation_scale * (Y @ a_hat) + F_total
    else:
        tau_comp, F = zero2, F_total
    learning = (
        settings.mode == "adaptive"
        and settings.adapt
        and beta > 0.0
        and settings.field_scale >= gains.adaptation.freeze_below_assistance
        and settings.compensation_scale > 0.0
    )
    if learning:
        p = v_m - np.array([c, 0.0])
        a_hat_dot = project_rate_to_bounds(a_hat, beta * adaptation_rate(Y, p, gains), gains)
    else:
        a_hat_dot = np.zeros(8)
    guard = knee_guard(q[1], qd[1])
    tau = tau_comp + tau_field
    if guard != 0.0:
        tau = tau + np.array([0.0, guard])
    return ControlOutput(tau, a_hat_dot, pr, s_dot, foot, v_m, F_total, F, Y, beta, guard)
