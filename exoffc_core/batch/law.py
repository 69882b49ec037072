"""The control law of ``adaptive.control_law`` for N legs at once
(Eq. 19–36; docs/formulation.md §Control and adaptation).

Same equations, same order of operations, arrays of shape (N,) per component instead of
Python floats: the field F_total (Eq. 17), τ = W â + Jᵀ R F_total with the Slotine–Li
regressor W at the reference rates q̇_r = J⁻¹ c t̂, q̈_r = J⁻¹ (ω c n̂ − J̇ q̇_r) (exact frame
term, ω from the capped curvature), the singularity fade β and the knee guard, and
â̇ = −P Yᵀ p (Eq. 33) with the dead zone, error gate and box projection of the gain set.
2×2 solves are written out (Cramer), so a leg's numbers differ from the single-leg law's
``np.linalg.solve`` by rounding only.

It covers what the simulated leg's loop runs by default: mode "adaptive", assistance and
compensation levels 1, no gain ramp in progress.

With the numba backend the law runs as ``batch_kernels.law`` (a compiled loop over legs, the same
formulas); ``control_law_batch_numpy`` stays the reference it is tested against.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from exoffc_core.batch import kernels as batch_kernels
from exoffc_core.batch.path import BatchPaths, BatchProjection
from exoffc_core.control.gains import FieldGains
from exoffc_core.control.law import KNEE_GUARD_DAMPING, KNEE_GUARD_STIFFNESS, SINGULAR_FULL, SINGULAR_ZERO
from exoffc_core.model.gait_path import MIN_FOCUS, NEWTON_ITERATIONS

_SIN_LO, _SIN_HI = math.sin(SINGULAR_ZERO), math.sin(SINGULAR_FULL)
_ONE_DEG = math.radians(1.0)


class BatchLawOutput(NamedTuple):
    """One evaluation of the law for N legs."""

    tau: np.ndarray
    """τ = Jᵀ R F (+ knee guard) [N·m], shape (N, 2)."""
    a_hat_dot: np.ndarray
    """â̇ (Eq. 33 with the gain set's guards and box projection), shape (N, 8)."""
    projection: BatchProjection
    v_t: np.ndarray
    """Tangential foot speed [m/s], shape (N,)."""
    v_n: np.ndarray
    """Normal foot speed ḋ [m/s], shape (N,)."""


class LawConstants(NamedTuple):
    """What the law needs of the gain set, as plain numbers and arrays (built once per run)."""

    c: float
    D_t: float
    K_ft: float
    K_dt: float
    K_n: float
    n: int
    K_dn: float
    kappa_cap: float
    P: np.ndarray
    P_diag: np.ndarray | None
    lower: np.ndarray | None
    upper: np.ndarray | None
    dead_zone: float
    error_gate: float | None

    @classmethod
    def of(cls, g: FieldGains) -> LawConstants:
        ad = g.adaptation
        box = ad.lower_bound is not None and ad.upper_bound is not None
        return cls(
            g.free_speed, g.tunnel_half_width, g.tangential_push, g.tangential_damping, g.normal_stiffness,
            g.normal_exponent, g.normal_damping, g.curvature_cap, ad.P,
            np.diag(ad.P).copy() if ad.is_diagonal else None,
            np.asarray(ad.lower_bound) if box else None, np.asarray(ad.upper_bound) if box else None,
            ad.dead_zone, ad.error_gate,
        )  # fmt: skip


def control_law_batch(
    q: np.ndarray,
    qd: np.ndarray,
    s_prev: np.ndarray,
    a_hat: np.ndarray,
    l1: np.ndarray,
    l2: np.ndarray,
    paths: BatchPaths,
    k: LawConstants,
    first: bool,
    max_phase_step: float = 0.01,
    exact_frame: bool = True,
) -> BatchLawOutput:
    """The law for N legs (``adaptive.control_law``, mode "adaptive", levels 1).

    Args:
        q: Joint angles [rad], shape (N, 2).
        qd: Joint rates [rad/s], shape (N, 2).
        s_prev: Phase σ [m] to continue from, shape (N,); on the ``first`` call, the phase of the
            global projection itself (no Newton step is taken from it).
        a_hat: Estimates â, shape (N, 8).
        l1: Thigh lengths [m], shape (N,).
        l2: Shank lengths [m], shape (N,).
        paths: The legs' paths.
        k: Gain constants (``LawConstants.of(gains)``).
        first: True on the first tick of a run.
        max_phase_step: Bound on |Δσ| per sample [m].
        exact_frame: Exact rotating-frame term (True) or the paper's Ω = 0.
    """
    if batch_kernels.use_kernels():
        return _control_law_kernel(q, qd, s_prev, a_hat, l1, l2, paths, k, first, max_phase_step, exact_frame)
    return control_law_batch_numpy(q, qd, s_prev, a_hat, l1, l2, paths, k, first, max_phase_step, exact_frame)


_CONSTANTS: dict[int, tuple] = {}


def _kernel_constants(k: LawConstants) -> tuple:
    """What ``batch_kernels.law`` reads of the gains (float vectors), built once per ``LawConstants``."""
    hit = _CONSTANTS.get(id(k))
    if hit is not None and hit[0] is k:
        return hit[1]
    gains = np.array([k.c, k.D_t, k.K_ft, k.K_dt, k.K_n, float(k.n), k.K_dn, k.kappa_cap, k.dead_zone,
                      math.nan if k.error_gate is None else k.error_gate])  # fmt: skip
    guard = np.array([_SIN_LO, _SIN_HI, SINGULAR_FULL, KNEE_GUARD_STIFFNESS, KNEE_GUARD_DAMPING, _ONE_DEG])
    box = k.lower is not None and k.upper is not None
    lower, upper = (np.array(k.lower, dtype=float), np.array(k.upper, dtype=float)) if box else (None, None)
    out = (gains, np.ascontiguousarray(k.P, dtype=float), k.P_diag is not None, lower, upper, guard)
    if len(_CONSTANTS) > 16:
        _CONSTANTS.clear()
    _CONSTANTS[id(k)] = (k, out)
    return out


def _control_law_kernel(q, qd, s_prev, a_hat, l1, l2, paths, k, first, max_phase_step, exact_frame):
    gains, P, p_diag, lower, upper, guard = _kernel_constants(k)
    tau, a_dot, proj, v = batch_kernels.law(
        q, qd, s_prev, a_hat, l1, l2, paths.kernel_tables, first, max_phase_step, NEWTON_ITERATIONS, MIN_FOCUS,
        exact_frame, gains, P, p_diag, lower, upper, guard,
    )  # fmt: skip
    return BatchLawOutput(tau, a_dot, BatchProjection(*proj), v[0], v[1])


def control_law_batch_numpy(
    q: np.ndarray,
    qd: np.ndarray,
    s_prev: np.ndarray,
    a_hat: np.ndarray,
    l1: np.ndarray,
    l2: np.ndarray,
    paths: BatchPaths,
    k: LawConstants,
    first: bool,
    max_phase_step: float = 0.01,
    exact_frame: bool = True,
) -> BatchLawOutput:
    """``control_law_batch`` on numpy (the reference of ``batch_kernels.law``), same arguments."""
    # Contiguous columns: numpy's sin and cos run at half speed on strided views.
    q1, q2, w1, w2 = (np.ascontiguousarray(v) for v in (q[:, 0], q[:, 1], qd[:, 0], qd[:, 1]))
    c1, s1 = np.cos(q1), np.sin(q1)
    q12 = q1 + q2
    c12, s12 = np.cos(q12), np.sin(q12)
    J00, J01 = l1 * c1 + l2 * c12, l2 * c12
    J10, J11 = -l1 * s1 - l2 * s12, -l2 * s12
    fx, fy = l1 * s1 + l2 * s12, l1 * c1 + l2 * c12
    xd0, xd1 = J00 * w1 + J01 * w2, J10 * w1 + J11 * w2
    pr = paths.frame(fx, fy, s_prev) if first else paths.track(fx, fy, s_prev, max_phase_step)
    tx, ty = pr.tx, pr.ty
    nx, ny = ty, -tx
    v_t = tx * xd0 + ty * xd1
    v_n = nx * xd0 + ny * xd1
    d = pr.d
    kappa = np.minimum(np.maximum(pr.kappa, -k.kappa_cap), k.kappa_cap)
    focus = np.maximum(1.0 - kappa * d, MIN_FOCUS)
    omega = kappa * v_t / focus if exact_frame else np.zeros_like(v_t)

    # Field (Eq. 17) and its joint torque Jᵀ R F_total.
    f_t = np.where(np.abs(d) <= k.D_t, k.K_ft - k.K_dt * v_t, 0.0)
    f_n = -k.K_n * d**k.n - k.K_dn * v_n
    r0, r1 = tx * f_t + nx * f_n, ty * f_t + ny * f_n
    tf0, tf1 = J00 * r0 + J10 * r1, J01 * r0 + J11 * r1

    # Singularity fade β (``adaptive.singularity_fade``).
    cq2, sq2 = np.cos(q2), np.sin(q2)
    sq = np.abs(sq2)
    x = np.clip((sq - _SIN_LO) / (_SIN_HI - _SIN_LO), 0.0, 1.0)
    beta = np.where(sq >= _SIN_HI, 1.0, np.where(sq <= _SIN_LO, 0.0, x * x * (3.0 - 2.0 * x)))
    live = beta > 0.0
    det = np.where(live, J00 * J11 - J01 * J10, 1.0)  # β = 0: the reference rates are not used

    # Reference rates q̇_r = J⁻¹ c t̂, q̈_r = J⁻¹ (ω c n̂ − J̇ q̇_r).
    c = k.c
    w12 = w1 + w2
    Jd00, Jd01 = -l1 * s1 * w1 - l2 * s12 * w12, -l2 * s12 * w12
    Jd10, Jd11 = -l1 * c1 * w1 - l2 * c12 * w12, -l2 * c12 * w12
    b0, b1 = c * tx, c * ty
    r_1, r_2 = (J11 * b0 - J01 * b1) / det, (J00 * b1 - J10 * b0) / det
    b0 = omega * c * nx - (Jd00 * r_1 + Jd01 * r_2)
    b1 = omega * c * ny - (Jd10 * r_1 + Jd11 * r_2)
    u_1, u_2 = (J11 * b0 - J01 * b1) / det, (J00 * b1 - J10 * b0) / det
    r_1, r_2, u_1, u_2 = beta * r_1, beta * r_2, beta * u_1, beta * u_2

    # Slotine–Li regressor W (``leg_model.regressor``), rows W0 (hip) and W1 (knee), shape (N, 8).
    cw1 = w2 * r_1 + w12 * r_2
    cw2 = -w1 * r_1
    m1, m2 = 2.0 * u_1 + u_2, u_1
    N = len(q1)
    W0, W1 = np.zeros((N, 8)), np.zeros((N, 8))
    W0[:, 0] = l1 * (cq2 * m1 - sq2 * cw1)
    W1[:, 0] = l1 * (cq2 * m2 - sq2 * cw2)
    W0[:, 1] = l1 * (sq2 * m1 + cq2 * cw1)
    W1[:, 1] = l1 * (sq2 * m2 + cq2 * cw2)
    W0[:, 2] = u_2
    W1[:, 2] = u_1 + u_2
    W0[:, 3] = u_1
    W0[:, 4] = W1[:, 4] = -s12
    W0[:, 5] = W1[:, 5] = c12
    W0[:, 6] = c1
    W0[:, 7] = -s1

    # Y = Rᵀ J⁻ᵀ W (Eq. 26–27), zero where β = 0.
    Z0 = (J11[:, None] * W0 - J10[:, None] * W1) / det[:, None]
    Z1 = (J00[:, None] * W1 - J01[:, None] * W0) / det[:, None]
    Y0 = np.where(live[:, None], tx[:, None] * Z0 + ty[:, None] * Z1, 0.0)
    Y1 = np.where(live[:, None], nx[:, None] * Z0 + ny[:, None] * Z1, 0.0)

    tau0 = (W0 * a_hat).sum(axis=1) + tf0
    tau1 = (W1 * a_hat).sum(axis=1) + tf1
    e = SINGULAR_FULL - q2
    guard = KNEE_GUARD_STIFFNESS * e - KNEE_GUARD_DAMPING * w2 * np.minimum(1.0, e / _ONE_DEG)
    tau1 = tau1 + np.where(e > 0.0, guard, 0.0)

    # â̇ = −P Yᵀ p (``adaptive.adaptation_rate``), scaled by β, then the box (``project_rate_to_bounds``).
    p0, p1 = v_t - c, v_n - 0.0
    norm = np.hypot(p0, p1)
    learn = live & (norm > k.dead_zone)
    if k.error_gate is not None:
        learn &= ~(norm > k.error_gate)
    scale = 1.0 - k.dead_zone / np.where(learn, norm, 1.0) if k.dead_zone > 0.0 else 1.0
    g = Y0 * p0[:, None] + Y1 * p1[:, None]
    Pg = g * k.P_diag if k.P_diag is not None else g @ k.P.T
    rate = beta[:, None] * (-Pg * (scale[:, None] if isinstance(scale, np.ndarray) else scale))
    if k.lower is not None and k.upper is not None:
        rate = np.where(((a_hat <= k.lower) & (rate < 0)) | ((a_hat >= k.upper) & (rate > 0)), 0.0, rate)
    a_hat_dot = np.where(learn[:, None], rate, 0.0)
    return BatchLawOutput(np.stack([tau0, tau1], axis=-1), a_hat_dot, pr, v_t, v_n)
