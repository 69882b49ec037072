"""The control law for one leg, compiled: its one implementation (paper Eq. 19–36; docs/formulation.md).

``leg_law`` is what every sampled loop runs: ``control.law.control_law`` (the single-leg controller,
which wraps its result in a ``ControlOutput``) and the batched loop (``batch.kernels``: one call per
leg). Its parts are compiled functions of their own, callable from Python as well (the tests check
each against an independent derivation):

- the path frame and tracking (``model.path_kernels``), the Slotine–Li regressor W
  (``model.regressor_kernel``);
- ``target_speed`` and ``field_force``: the speed the field pushes toward (constant, or the natural profile c(σ)
  of formulation §Extension 1) and the tunnel field F_total (Eq. 16–17);
- ``singularity_fade`` and ``knee_guard`` (the knee singularity, see ``control.law``);
- the reference rates q̇_r = J⁻¹ c t̂, q̈_r = J⁻¹ (ω c n̂ + ċ t̂ − J̇ q̇_r), 2×2 solves written out;
- ``adaptation_rate``: â̇ = −P (Yᵀ p + Σ (â − â_0)) (Eq. 33, with formulation §Extension 2's forgetting) with
  the dead zone, the error gate and the box;
  ``euler_step``: â's sampled step, clipped to the box.

Gains arrive as records (``LawGains``, ``FieldRecord``, ``AdaptationRecord``: NamedTuples numba
compiles as structs) built once per gain set by ``law_gains``; what changes per tick (the levels,
a ramp's blend, the mode's switches) as a ``LawSwitches``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from exoffc_core.control.gains import FieldGains
from exoffc_core.jit import njit
from exoffc_core.model.path_kernels import MIN_FOCUS, frame, newton, speed_shape
from exoffc_core.model.regressor_kernel import regressor_into

SINGULAR_FULL = math.radians(6.0)
"""Knee angle [rad] above which the task-space terms act fully."""
SINGULAR_ZERO = math.radians(3.0)
"""Knee angle [rad] below which the task-space terms and adaptation are off."""
KNEE_GUARD_STIFFNESS = 300.0
"""[N·m/rad]: flexing knee torque per radian of extension below SINGULAR_FULL."""
KNEE_GUARD_DAMPING = 10.0
"""[N·m·s/rad]: knee damping inside the guard zone (ramped in over its first degree)."""
KNEE_GUARD_DAMPING_RAMP = math.radians(1.0)
"""[rad]: the guard's damping reaches its full value this far into the zone."""
_SIN_LO, _SIN_HI = math.sin(SINGULAR_ZERO), math.sin(SINGULAR_FULL)


class FieldRecord(NamedTuple):
    """The tunnel field's gains (Eq. 16–17) and the law's path gains, SI."""

    free_speed: float
    """c [m/s]: the tangential speed the field pushes toward."""
    curvature_cap: float
    """|κ| bound [1/m] in the rotating-frame term."""
    tunnel_half_width: float
    tangential_push: float
    tangential_damping: float
    normal_stiffness: float
    normal_exponent: int
    normal_damping: float
    cadence: float
    """f [gait cycles/s] of natural timing, the target speed c(σ) = f · g(σ) (0: constant speed, c = K_ft / K_dt)."""


class AdaptationRecord(NamedTuple):
    """The adaptation law's gain and guards (``gains.AdaptationGains``)."""

    P: np.ndarray
    """(8, 8), read-only."""
    diagonal: bool
    box: bool
    """Whether â has a box; ``lower``, ``upper`` (8,) are its bounds (zeros without one)."""
    lower: np.ndarray
    upper: np.ndarray
    dead_zone: float
    error_gate: float
    """NaN: no gate."""
    forgetting: np.ndarray
    """Σ (8,): the forgetting weights Σ_i = ρ_i / P_ii (formulation §Extension 2; zeros: none), read-only."""
    forgetting_model: np.ndarray
    """â_0 (8,): what forgetting decays â toward, read-only."""
    forgets: bool
    """Whether some Σ_i > 0."""


class LawGains(NamedTuple):
    """A gain set as the compiled law reads it: two flat records (numba's parallel loops take no nested ones)."""

    field: FieldRecord
    adaptation: AdaptationRecord


class LawSwitches(NamedTuple):
    """What a tick sets besides the gains: levels, a ramp's blend and the mode's switches."""

    field_on: bool
    """False: mode "none" (no torque, no adaptation; the projection is still computed)."""
    compensate: bool
    """Apply the model compensation W â (modes "adaptive" and "known", compensation level > 0)."""
    learning: bool
    """Adapt this tick (mode "adaptive", not frozen, the field's level at or above its floor, the compensation
    level at 1)."""
    forgetting: bool
    """Forget while adapting (the gain set's Σ; off against hardware unless the set allows it there)."""
    exact_frame: bool
    """The exact rotating-frame term ω c n̂ in q̈_r (False: the paper's Ω = 0)."""
    field_scale: float
    compensation_scale: float
    blend: float
    """Weight of the gain set's field in a ramp's blend (1: no blend); the other set (``leg_law``'s
    ``blend_from``) has the rest."""
    max_phase_step: float
    """Bound on |Δσ| per tick [m]."""


class LawResult(NamedTuple):
    """One evaluation for one leg (``control.law.ControlOutput`` has the same quantities as arrays)."""

    tau_hip: float
    tau_knee: float
    s: float
    px: float
    py: float
    tx: float
    ty: float
    d: float
    kappa: float
    """Curvature at P_d, as the path has it (the law uses it capped)."""
    speed: float
    foot_x: float
    foot_y: float
    v_t: float
    v_n: float
    s_dot: float
    field_t: float
    field_n: float
    force_t: float
    force_n: float
    beta: float
    guard: float
    joint_hip: float
    joint_knee: float
    """τ's joint-space part: τ = Jᵀ R (force_t, force_n) + (joint_hip, joint_knee). The knee guard; where
    β = 0, the gravity compensation too (Y is zero there: J⁻ᵀ is not formed, so it has no task force)."""


_CACHE: dict[int, tuple[FieldGains, LawGains]] = {}


def field_record(g: FieldGains) -> FieldRecord:
    """The field record of ``g``."""
    return FieldRecord(float(g.free_speed), float(g.curvature_cap), g.tunnel_half_width, g.tangential_push,
                       g.tangential_damping, g.normal_stiffness, int(g.normal_exponent), g.normal_damping,
                       0.0 if g.cadence is None else float(g.cadence))  # fmt: skip


def law_gains(g: FieldGains) -> LawGains:
    """The record of ``g`` (built once per gain set object, then reused)."""
    hit = _CACHE.get(id(g))
    if hit is not None and hit[0] is g:
        return hit[1]
    ad = g.adaptation
    box = ad.lower_bound is not None and ad.upper_bound is not None
    arrays = [np.ascontiguousarray(ad.P, dtype=float)]
    arrays += [np.array(b if box else np.zeros(8), dtype=float) for b in (ad.lower_bound, ad.upper_bound)]
    arrays += [np.array(ad.forgetting_weights, dtype=float), np.array(ad.forgetting_model, dtype=float)]
    for a in arrays:
        a.setflags(write=False)
    adaptation = AdaptationRecord(arrays[0], bool(ad.is_diagonal), box, arrays[1], arrays[2], float(ad.dead_zone),
                                  math.nan if ad.error_gate is None else float(ad.error_gate), arrays[3], arrays[4],
                                  bool(ad.forgets))  # fmt: skip
    out = LawGains(field_record(g), adaptation)
    if len(_CACHE) > 32:
        _CACHE.clear()
    _CACHE[id(g)] = (g, out)
    return out


@njit
def target_speed(f, g, dg):
    """The tangential speed the field pushes toward and its slope along the path: (c [m/s], dc/dσ [1/s]). Constant
    speed (``f.cadence`` 0): (K_ft / K_dt, 0); natural timing: (f g, f g') for the profile's shape g(σ), g'(σ)."""
    if f.cadence == 0.0:
        return f.free_speed, 0.0
    return f.cadence * g, f.cadence * dg


@njit
def field_force(d, v_t, v_n, f, c):
    """F_total in O_p [N] (Eq. 16–17, φ = 1 inside the tunnel |d| ≤ D_t): (φ(d) (K_ft − K_dt v_t), −K_n dⁿ − K_dn ḋ)
    at constant speed; with natural timing the push is K_dt c(σ) (formulation §Extension 1): φ(d) K_dt (c − v_t)."""
    if abs(d) > f.tunnel_half_width:
        f_t = 0.0
    elif f.cadence == 0.0:
        f_t = f.tangential_push - f.tangential_damping * v_t
    else:
        f_t = f.tangential_damping * (c - v_t)
    f_n = -f.normal_stiffness * d**f.normal_exponent - f.normal_damping * v_n
    return f_t, f_n


@njit
def singularity_fade(q2):
    """β: 1 for |sin q2| ≥ sin 6°, 0 for ≤ sin 3°, a smoothstep between."""
    s = abs(math.sin(q2))
    if s >= _SIN_HI:
        return 1.0
    if s <= _SIN_LO:
        return 0.0
    x = (s - _SIN_LO) / (_SIN_HI - _SIN_LO)
    return x * x * (3.0 - 2.0 * x)


@njit
def knee_guard(q2, q2_dot):
    """Knee torque [N·m] that keeps the knee out of hyperextension (zero for q2 ≥ SINGULAR_FULL):
    K·e − D·q̇2·min(1, e / 1°) with e = SINGULAR_FULL − q2 > 0, continuous in q2 and q̇2."""
    e = SINGULAR_FULL - q2
    if e <= 0.0:
        return 0.0
    return KNEE_GUARD_STIFFNESS * e - KNEE_GUARD_DAMPING * q2_dot * min(1.0, e / KNEE_GUARD_DAMPING_RAMP)


@njit
def project_to_box(a_hat, rate, ad, out):
    """``rate`` into ``out`` (8,) with every component that pushes â out at a bound of the box zeroed."""
    for j in range(8):
        r = rate[j]
        if ad.box and ((a_hat[j] <= ad.lower[j] and r < 0.0) or (a_hat[j] >= ad.upper[j] and r > 0.0)):
            r = 0.0
        out[j] = r


@njit
def adaptation_rate(Y, p_t, p_n, a_hat, ad, scale, forget, out):
    """â̇ = scale · (−P (Yᵀ p + Σ (â − â_0))) (Eq. 33; with forgetting, formulation §Extension 2) into ``out`` (8,),
    then the box (``project_to_box``). ``scale``: the singularity fade β; ``forget``: the tick's forgetting switch
    (the term runs when the gain set has one).

    The guards act on |p|: the error gate holds everything while |p| > gate; the dead zone takes the gradient term
    alone, p scaled by 1 − dz/|p| above the zone and none at or below it, so the rate is continuous at the zone's
    edge, and forgetting runs inside the zone as outside (a patient who tracks well is inside it: that is where the
    compensation must keep yielding). Returns whether it adapts."""
    norm = math.hypot(p_t, p_n)
    forgetting = forget and ad.forgets
    if (norm <= ad.dead_zone and not forgetting) or (not math.isnan(ad.error_gate) and norm > ad.error_gate):
        out[:] = 0.0
        return False
    if norm <= ad.dead_zone:
        shrink = 0.0
    else:
        shrink = 1.0 - ad.dead_zone / norm if ad.dead_zone > 0.0 else 1.0
    for j in range(8):  # (P Yᵀ p)_j and (P Σ (â − â_0))_j, with (Yᵀ p)_m = Y[0, m] p_t + Y[1, m] p_n formed as needed
        if ad.diagonal:
            pg = ad.P[j, j] * (Y[0, j] * p_t + Y[1, j] * p_n)
            pf = ad.P[j, j] * (ad.forgetting[j] * (a_hat[j] - ad.forgetting_model[j])) if forgetting else 0.0
        else:
            pg = pf = 0.0
            for m in range(8):
                pg += ad.P[j, m] * (Y[0, m] * p_t + Y[1, m] * p_n)
                if forgetting:
                    pf += ad.P[j, m] * (ad.forgetting[m] * (a_hat[m] - ad.forgetting_model[m]))
        out[j] = scale * (-(pg * shrink + pf)) if forgetting else scale * (-pg * shrink)
    project_to_box(a_hat, out, ad, out)
    return True


@njit
def euler_step(a_hat, a_dot, dt, ad):
    """â ← â + dt â̇ in place, clipped to the box of ``ad`` (``AdaptationRecord``) when it has one."""
    for j in range(8):
        x = a_hat[j] + dt * a_dot[j]
        if ad.box:
            x = ad.upper[j] if x > ad.upper[j] else (ad.lower[j] if x < ad.lower[j] else x)
        a_hat[j] = x


@njit
def path_regressors(l1, l2, q1, q2, w1, w2, tx, ty, c, omega, c_rate, beta, W, Y):
    """W and Y = Rᵀ J⁻ᵀ W (Eq. 26–27, Y a = H_p [c, 0] + A [ċ, 0] + G_p, exact H_p when ω ≠ 0) at the
    reference rates q̇_r = β J⁻¹ c t̂, q̈_r = β J⁻¹ (ω c n̂ + ċ t̂ − J̇ q̇_r), ċ = c'(σ) σ̇ the target speed's
    rate along the path (``c_rate``; 0 at constant speed; formulation §Extension 1): W (2, 8) always (at β = 0
    it is the gravity regressor alone), Y (2, 8) zero where β = 0 (J⁻¹ is not formed there)."""
    c1, s1 = math.cos(q1), math.sin(q1)
    c12, s12 = math.cos(q1 + q2), math.sin(q1 + q2)
    _regressors_at(l1, l2, c1, s1, math.cos(q2), math.sin(q2), c12, s12, w1, w2, tx, ty, c, omega, c_rate, beta, W,
                   Y)  # fmt: skip


@njit
def _regressors_at(l1, l2, c1, s1, c2, s2, c12, s12, w1, w2, tx, ty, c, omega, c_rate, beta, W, Y):
    # ``path_regressors`` with the pose's cosines and sines given (the law has them already).
    J00, J01 = l1 * c1 + l2 * c12, l2 * c12
    J10, J11 = -l1 * s1 - l2 * s12, -l2 * s12
    nx, ny = ty, -tx
    r_1 = r_2 = u_1 = u_2 = 0.0
    det = 1.0
    if beta > 0.0:
        det = J00 * J11 - J01 * J10
        w12 = w1 + w2
        Jd00, Jd01 = -l1 * s1 * w1 - l2 * s12 * w12, -l2 * s12 * w12
        Jd10, Jd11 = -l1 * c1 * w1 - l2 * c12 * w12, -l2 * c12 * w12
        b0, b1 = c * tx, c * ty
        r_1, r_2 = (J11 * b0 - J01 * b1) / det, (J00 * b1 - J10 * b0) / det
        b0 = omega * c * nx - (Jd00 * r_1 + Jd01 * r_2)
        b1 = omega * c * ny - (Jd10 * r_1 + Jd11 * r_2)
        if c_rate != 0.0:  # natural timing (at constant speed the sums stay as they were, bit for bit)
            b0, b1 = b0 + c_rate * tx, b1 + c_rate * ty
        u_1, u_2 = (J11 * b0 - J01 * b1) / det, (J00 * b1 - J10 * b0) / det
        r_1, r_2, u_1, u_2 = beta * r_1, beta * r_2, beta * u_1, beta * u_2
    regressor_into(l1, c1, s1, c2, s2, c12, s12, w1, w2, r_1, r_2, u_1, u_2, W)
    for j in range(8):
        if beta > 0.0:
            z0 = (J11 * W[0, j] - J10 * W[1, j]) / det
            z1 = (J00 * W[1, j] - J01 * W[0, j]) / det
            Y[0, j] = tx * z0 + ty * z1
            Y[1, j] = nx * z0 + ny * z1
        else:
            Y[0, j] = Y[1, j] = 0.0


@njit
def leg_law(q1, q2, w1, w2, l1, l2, a_hat, s0, track, table, field, adaptation, switches, blend_from, W, Y, a_dot):
    """τ, â̇ and the task-space quantities of one leg (Eq. 19–36): F = Y â + F_total, τ = W â + Jᵀ R F_total
    (+ the knee guard), â̇ = −β P Yᵀ p, with Y = Rᵀ J⁻ᵀ W at the faded reference rates.

    Args:
        q1, q2, w1, w2: Joint angles [rad] and rates [rad/s].
        l1, l2: Thigh and shank lengths [m].
        a_hat: The estimate applied (8,) (in mode "known": the true a).
        s0: The phase σ [m] to continue from; with ``track`` False the frame is taken at it (the
            first tick, after a global projection) and no Newton step is made.
        table: The path's spline (``GaitPath.spline_table`` or one leg's rows of a stacked table).
        field, adaptation: The gain set's records (``law_gains``).
        switches: ``LawSwitches``; blend_from: the field of the set a ramp blends from (used when
            ``switches.blend`` < 1).
        W, Y: (2, 8) out: the regressor at the faded reference rates, and Y (zero where β = 0).
        a_dot: (8,) out: â̇ (zero unless learning).

    Returns:
        ``LawResult``.
    """
    coef, knots, seg_base, knot_base, n_seg, h, length = table
    c1, s1 = math.cos(q1), math.sin(q1)
    c12, s12 = math.cos(q1 + q2), math.sin(q1 + q2)
    J00, J01 = l1 * c1 + l2 * c12, l2 * c12
    J10, J11 = -l1 * s1 - l2 * s12, -l2 * s12
    fx, fy = l1 * s1 + l2 * s12, l1 * c1 + l2 * c12
    xd0, xd1 = J00 * w1 + J01 * w2, J10 * w1 + J11 * w2
    s = newton(coef, knots, seg_base, knot_base, n_seg, h, length, fx, fy, s0, switches.max_phase_step) if track else s0
    s, px, py, tx, ty, d, kappa_raw, speed = frame(coef, knots, seg_base, knot_base, n_seg, h, length, fx, fy, s)
    nx, ny = ty, -tx
    v_t = tx * xd0 + ty * xd1
    v_n = nx * xd0 + ny * xd1
    kappa = min(max(kappa_raw, -field.curvature_cap), field.curvature_cap)
    focus = max(1.0 - kappa * d, MIN_FOCUS)
    s_dot = v_t / (speed * max(1.0 - kappa_raw * d, MIN_FOCUS))
    omega = kappa * v_t / focus if switches.exact_frame else 0.0
    a_dot[:] = 0.0
    if not switches.field_on:
        W[:] = 0.0
        Y[:] = 0.0
        return LawResult(0.0, 0.0, s, px, py, tx, ty, d, kappa_raw, speed, fx, fy, v_t, v_n, s_dot, 0.0, 0.0, 0.0,
                         0.0, 0.0, 0.0, 0.0, 0.0)  # fmt: skip

    # The target speed c(σ) and its rate ċ = c'(σ) σ̇ (constant speed: c = K_ft / K_dt, ċ = 0).
    g = dg = 0.0
    if field.cadence != 0.0 or blend_from.cadence != 0.0:
        g, dg = speed_shape(coef, knots, seg_base, knot_base, n_seg, h, length, s)
    c, dc = target_speed(field, g, dg)

    # The field F_total (Eq. 17) at the assistance level, blended during a ramp that changes n or the timing (each
    # set's field at its own target speed).
    f_t, f_n = field_force(d, v_t, v_n, field, c)
    f_t, f_n = switches.field_scale * f_t, switches.field_scale * f_n
    w = switches.blend
    if w < 1.0:
        c_from, dc_from = target_speed(blend_from, g, dg)
        o_t, o_n = field_force(d, v_t, v_n, blend_from, c_from)
        f_t = w * f_t + (1.0 - w) * (switches.field_scale * o_t)
        f_n = w * f_n + (1.0 - w) * (switches.field_scale * o_n)
        if (field.cadence == 0.0) != (blend_from.cadence == 0.0):  # between the timings: the target speed blends too
            c, dc = w * c + (1.0 - w) * c_from, w * dc + (1.0 - w) * dc_from
    r0, r1 = tx * f_t + nx * f_n, ty * f_t + ny * f_n
    tau_f0, tau_f1 = J00 * r0 + J10 * r1, J01 * r0 + J11 * r1

    # The regressors at the reference rates, faded by β near the knee singularity (J⁻¹ unbounded there).
    beta = singularity_fade(q2)
    _regressors_at(l1, l2, c1, s1, math.cos(q2), math.sin(q2), c12, s12, w1, w2, tx, ty, c, omega, dc * s_dot, beta,
                   W, Y)  # fmt: skip

    # τ = W â + Jᵀ R F_total; F = Y â + F_total.
    tau0, tau1 = tau_f0, tau_f1
    force_t, force_n = f_t, f_n
    joint0 = joint1 = 0.0
    if switches.compensate:
        k = switches.compensation_scale
        wa0 = wa1 = ya0 = ya1 = 0.0
        for j in range(8):
            wa0 += W[0, j] * a_hat[j]
            wa1 += W[1, j] * a_hat[j]
            ya0 += Y[0, j] * a_hat[j]
            ya1 += Y[1, j] * a_hat[j]
        tau0, tau1 = k * wa0 + tau_f0, k * wa1 + tau_f1
        force_t, force_n = k * ya0 + f_t, k * ya1 + f_n
        if beta <= 0.0:  # W is the gravity regressor alone here, and Y zero
            joint0, joint1 = k * wa0, k * wa1
    if switches.learning and beta > 0.0:
        adaptation_rate(Y, v_t - c, v_n, a_hat, adaptation, beta, switches.forgetting, a_dot)
    guard = knee_guard(q2, w2)
    tau1 = tau1 + guard
    return LawResult(tau0, tau1, s, px, py, tx, ty, d, kappa_raw, speed, fx, fy, v_t, v_n, s_dot, f_t, f_n, force_t,
                     force_n, beta, guard, joint0, joint1 + guard)  # fmt: skip
