"""The desired path's periodic cubic spline, compiled: evaluation, the path frame and Newton tracking.

The one implementation of ``GaitPath``'s arithmetic (docs/path.md): ``GaitPath`` calls these for one
path, the control law's kernel for each leg. A spline table is ``coef`` (segments, 8): per segment
the cubic's coefficients of x then y, highest power first, in the segment's offset u = σ − knot, then those of
the speed profile's shape g(σ) (``model.speed_profile``; columns 8–11);
``knots`` (segments + 1,): the segments' start σ and, last, L. Several paths may share one stacked
table: a path's segments start at row ``seg_base``, its knots at ``knot_base``.
"""

from __future__ import annotations

import math

from exoffc_core.jit import njit

MIN_FOCUS = 0.05
"""Floor of the focal factor 1 − κ d (and of Newton's curvature term, as a fraction of |C'|²)."""
NEWTON_ITERATIONS = 6
"""Newton steps of ``track`` at most (from the last phase it converges in 2–3)."""


@njit
def wrap(s, length):
    """σ mod L (Python's ``%``), computed only where σ left [0, L)."""
    if s >= 0.0 and s < length:
        return s
    return s % length


@njit
def locate(knots, knot_base, n, h, length, s):
    """The segment of σ (wrapped) and the offset into it: (i, u = σ − knots[i]). The knots are nearly
    uniform (spacing ≈ h), so a guess from σ / h is at most a step or two off."""
    s = wrap(s, length)
    i = 0 if math.isnan(s) else min(int(s / h), n - 1)  # NaN never reaches here; no out-of-bounds read if it did
    while i > 0 and s < knots[knot_base + i]:
        i -= 1
    while i < n - 1 and s >= knots[knot_base + i + 1]:
        i += 1
    return i, s - knots[knot_base + i]


@njit
def gait_phase_at(knots, phase_coef, n, h, length, s):
    """The gait phase in [0, 1) at σ: the phase spline's cubic (``phase_coef`` (segments, 4), highest power first)
    plus σ / L, mod 1."""
    i, u = locate(knots, 0, n, h, length, s)
    c0, c1, c2, c3 = phase_coef[i, 0], phase_coef[i, 1], phase_coef[i, 2], phase_coef[i, 3]
    return (((c0 * u + c1) * u + c2) * u + c3 + (knots[i] + u) / length) % 1.0


@njit
def evaluate(coef, knots, seg_base, knot_base, n, h, length, s):
    """C, C', C'' at σ (wrapped): (x, y, x', y', x'', y'')."""
    i, u = locate(knots, knot_base, n, h, length, s)
    r = seg_base + i
    a0, a1, a2, a3 = coef[r, 0], coef[r, 1], coef[r, 2], coef[r, 3]
    b0, b1, b2, b3 = coef[r, 4], coef[r, 5], coef[r, 6], coef[r, 7]
    x = ((a0 * u + a1) * u + a2) * u + a3
    y = ((b0 * u + b1) * u + b2) * u + b3
    dx = (3 * a0 * u + 2 * a1) * u + a2
    dy = (3 * b0 * u + 2 * b1) * u + b2
    return x, y, dx, dy, 6 * a0 * u + 2 * a1, 6 * b0 * u + 2 * b1


@njit
def newton(coef, knots, seg_base, knot_base, n, h, length, fx, fy, s0, max_step):
    """σ of the point closest to the foot (fx, fy) [m] near ``s0``: Newton on ½|P − C(σ)|² from it,
    ``NEWTON_ITERATIONS`` steps at most, |σ − s0| ≤ ``max_step`` [m]; the Hessian is floored at
    ``MIN_FOCUS`` |C'|² (beyond the focal point the distance has no minimum there). Not wrapped."""
    s = s0
    lo, hi = s0 - max_step, s0 + max_step
    for _ in range(NEWTON_ITERATIONS):
        x, y, dx, dy, ddx, ddy = evaluate(coef, knots, seg_base, knot_base, n, h, length, s)
        ex, ey = fx - x, fy - y
        grad = ex * dx + ey * dy
        sp2 = dx * dx + dy * dy
        hess = max(sp2 - (ex * ddx + ey * ddy), MIN_FOCUS * sp2)
        s_new = min(max(s + grad / hess, lo), hi)
        converged = abs(s_new - s) < 1e-12
        s = s_new
        if converged:
            break
    return s


@njit
def frame(coef, knots, seg_base, knot_base, n, h, length, fx, fy, s):
    """The path frame O_p at σ for the foot (fx, fy): (σ wrapped, P_d x, P_d y, t̂ x, t̂ y, d, κ, |C'|),
    with n̂ = (t̂ y, −t̂ x), d = n̂·(P − P_d) and κ the signed curvature (dt̂/dσ = κ n̂)."""
    x, y, dx, dy, ddx, ddy = evaluate(coef, knots, seg_base, knot_base, n, h, length, s)
    sp = math.hypot(dx, dy)
    tx, ty = dx / sp, dy / sp
    kappa = -(dx * ddy - dy * ddx) / sp**3.0
    d = ty * (fx - x) - tx * (fy - y)
    return wrap(s, length), x, y, tx, ty, d, kappa, sp


@njit
def unwrap_phase(state, s, length):
    """σ continued past the path's end: ``state`` = (total [m], previous σ [m], whether a total is held), in
    place; the step from the previous σ is taken in [−L/2, L/2)."""
    if state[2] == 0.0:
        state[0], state[2] = s, 1.0
    else:
        state[0] = state[0] + ((s - state[1] + 0.5 * length) % length - 0.5 * length)
    state[1] = s
    return state[0]


@njit
def speed_shape(coef, knots, seg_base, knot_base, n, h, length, s):
    """The speed profile's shape at σ (wrapped): (g [m per cycle], g' = dg/dσ [1 per cycle]), from the table's
    columns 8–11, the cubic of ``model.speed_profile`` on the path's own segments."""
    i, u = locate(knots, knot_base, n, h, length, s)
    r = seg_base + i
    c0, c1, c2, c3 = coef[r, 8], coef[r, 9], coef[r, 10], coef[r, 11]
    return ((c0 * u + c1) * u + c2) * u + c3, (3 * c0 * u + 2 * c1) * u + c2
