"""The reference walked in time: σ(t) of a foot that follows the path exactly at the natural speed profile.

σ̇ = c(σ) = f g(σ) (``model.speed_profile``, f the cadence in gait cycles per second), integrated by classical RK4
with step ``dt`` from σ(0). It is what the field's tangential push asks of the foot on the path, and so the
reference against which the loop's motion, its torques (``model.reference_demand`` is checked against it) and its
frequency content (docs/path.md §What the knee's reference contains) are measured.
"""

from __future__ import annotations

import numpy as np

from exoffc_core.errors import InvalidParameter
from exoffc_core.model.gait_path import GaitPath


def walk(path: GaitPath, cadence: float, seconds: float, dt: float = 1e-3, s0: float = 0.0) -> np.ndarray:
    """σ [m] (unwrapped: it grows by L per cycle) at t = 0, dt, … for ``seconds`` [s] at ``cadence`` [cycles/s]."""
    if not (cadence > 0.0 and seconds > 0.0 and dt > 0.0 and np.isfinite(cadence + seconds + dt)):
        raise InvalidParameter(f"cadence, seconds and dt must be positive and finite, got {cadence}, {seconds}, {dt}")

    def c(s: float) -> float:
        return cadence * path.speed_shape(s % path.length)[0]

    n = int(round(seconds / dt))
    sigma = np.empty(n)
    s = float(s0)
    for k in range(n):
        sigma[k] = s
        k1 = c(s)
        k2 = c(s + 0.5 * dt * k1)
        k3 = c(s + 0.5 * dt * k2)
        s += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + c(s + dt * k3))
    return sigma
