"""The tunnel force field F_total in the path frame O_p (paper Eq. 10–17; docs/formulation.md §Force field).

All quantities SI; vectors in O_p are (tangential, normal) components.
"""

from __future__ import annotations

import numpy as np

from exoffc_core.control.gains import FieldGains
from exoffc_core.control.law_kernel import field_force, law_gains
from exoffc_core.errors import InvalidParameter


def force_field(d: float, v_m: np.ndarray, gains: FieldGains, c: float | None = None) -> np.ndarray:
    r"""Total field force F_total in O_p (Eq. 16–17).

    F_total = [φ(d) (K_ft − K_dt v_t),  −K_n dⁿ − K_dn ḋ],  φ(d) = 1 if |d| ≤ D_t else 0, ḋ = v_n; with natural
    timing (``gains.cadence``) the push is K_dt c(σ): φ(d) K_dt (c − v_t).

    Args:
        d: Signed distance n̂·(P − P_d) [m].
        v_m: Foot velocity in O_p, (v_t, v_n) [m/s], shape (2,).
        gains: Field gains.
        c: The target speed c(σ) at P_d [m/s] (natural timing; unused at constant speed).

    Returns:
        F_total [N], shape (2,): (F_t, F_n), as the control law computes it (``law_kernel.field_force``).
    """
    if gains.cadence is not None and c is None:
        raise InvalidParameter("natural timing: the target speed c(σ) at P_d is needed")
    f = law_gains(gains).field
    return np.array(field_force(float(d), float(v_m[0]), float(v_m[1]), f, f.free_speed if c is None else float(c)))


def field_energy(d: float, gains: FieldGains) -> float:
    """Potential of the normal pull, K_n d^(n+1)/(n+1) [J] (the second term of V, Eq. 21)."""
    n = gains.normal_exponent
    return gains.normal_stiffness * d ** (n + 1) / (n + 1)
