"""The Slotine–Li regressor of the two-link leg, compiled: W with W a = M(q) q̈_r + C(q, q̇) q̇_r + G(q).

The one implementation: ``leg_model.regressor`` (Python callers, the tests' derivations) and the
control law's kernel (``control.law_kernel``) call it. The parameter vector a and its 8 entries are
those of docs/formulation.md §Dynamics (``leg_model``).
"""

from __future__ import annotations

from exoffc_core.jit import njit


@njit
def regressor_into(l1, c1, s1, c2, s2, c12, s12, w1, w2, r1, r2, u1, u2, W):
    """W (2, 8) at q (given as cos/sin of q1, q2 and q1 + q2), q̇ = (w1, w2) and the reference rates
    q̇_r = (r1, r2), q̈_r = (u1, u2); with q̇_r = q̇, q̈_r = q̈ it is the inverse-dynamics regressor."""
    # C q̇_r = h (cw1, cw2) with h = l1 (a2 c2 − a1 s2)
    cw1 = w2 * r1 + (w1 + w2) * r2
    cw2 = -w1 * r1
    # M q̈_r: the part multiplying k = l1 (a1 c2 + a2 s2) is (2 u1 + u2, u1)
    m1, m2 = 2.0 * u1 + u2, u1
    W[0, 0] = l1 * (c2 * m1 - s2 * cw1)
    W[1, 0] = l1 * (c2 * m2 - s2 * cw2)
    W[0, 1] = l1 * (s2 * m1 + c2 * cw1)
    W[1, 1] = l1 * (s2 * m2 + c2 * cw2)
    W[0, 2] = u2
    W[1, 2] = u1 + u2
    W[0, 3] = u1
    W[1, 3] = 0.0
    W[0, 4] = -s12
    W[1, 4] = -s12
    W[0, 5] = c12
    W[1, 5] = c12
    W[0, 6] = c1
    W[1, 6] = 0.0
    W[0, 7] = -s1
    W[1, 7] = 0.0
