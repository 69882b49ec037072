"""Natural timing along the path: the speed profile c(σ) = cadence · g(σ) (docs/formulation.md §Extension 1).

The reference keeps the gait phase ϕ(σ) of each of its points (``GaitPath.gait_phase``), so dσ/dϕ is the
reference's own speed per unit of the gait cycle [m per cycle]: slow near heel strike, where the foot almost
stops relative to the hip, fastest in mid-swing. The profile's shape g(σ) [m per cycle] is that speed

1. floored smoothly at ``floor_fraction`` of its mean, so the field never stops pushing (the raw speed falls to
   about 2 % of its mean at the heel-strike tip): ½ (v + v_min + √((v − v_min)² + ε²)), ε = v_min / 4;
2. smoothed by a periodic Gaussian of standard deviation ``smoothing`` [m] of σ;
3. fitted by a periodic cubic spline on the path's own knots (C², so c and c' are continuous);
4. scaled by k so that ∫₀ᴸ dσ / g(σ) = 1: at cadence f [cycles/s] the profile c = f g then takes exactly
   1 / f per cycle, whatever the floor and the smoothing did (they would otherwise shorten it by several per cent).

The floor is a fraction of the mean, so it scales with the cadence too: every cadence has the same shape and
one table serves them all (the law multiplies by f). ``profile_columns`` gives the spline as the four columns the
path's spline table carries after its eight of C(σ) (``path_kernels.speed_shape`` evaluates them).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import CubicSpline

from exoffc_core.errors import InvalidParameter
from exoffc_core.model.path_geometry import gaussian_smooth_periodic

FLOOR_FRACTION = 0.2
"""The smooth floor of g as a fraction of its mean (``SpeedProfileSettings.floor_fraction``)."""
SMOOTHING = 0.02
"""Standard deviation [m of σ] of the Gaussian that smooths g (``SpeedProfileSettings.smoothing``)."""
QUADRATURE_POINTS = 64
"""Points per spline segment of the quadrature of ∫ dσ / g (Gauss–Legendre)."""


@dataclasses.dataclass(frozen=True)
class SpeedProfileSettings:
    """How the shape g(σ) is made from the reference's timing (module docstring).

    Args:
        floor_fraction: The smooth floor as a fraction of the mean of dσ/dϕ, in (0, 1).
        smoothing: Standard deviation of the smoothing Gaussian [m of σ], ≥ 0 (0: none).
    """

    floor_fraction: float = FLOOR_FRACTION
    smoothing: float = SMOOTHING

    def __post_init__(self) -> None:
        if not (0.0 < self.floor_fraction < 1.0):
            raise InvalidParameter(f"floor_fraction must be in (0, 1), got {self.floor_fraction!r}")
        if not (0.0 <= self.smoothing <= 0.2):
            raise InvalidParameter(f"smoothing must be in [0, 0.2] m, got {self.smoothing!r}")


DEFAULT_SETTINGS = SpeedProfileSettings()
"""The rounded reference's profile: floor 20 % of the mean, 2 cm smoothing."""


def _inverse_integral(spline: CubicSpline, knots: np.ndarray) -> float:
    # ∫ dσ / g(σ) over the loop, Gauss–Legendre on every segment.
    x, w = np.polynomial.legendre.leggauss(QUADRATURE_POINTS)
    a, b = knots[:-1, None], knots[1:, None]
    s = 0.5 * (b - a) * x[None, :] + 0.5 * (a + b)
    return float(np.sum(0.5 * (b - a) * w[None, :] / spline(s)))


def shape_spline(knots: np.ndarray, phase_rate: np.ndarray,
                 settings: SpeedProfileSettings = DEFAULT_SETTINGS) -> CubicSpline:  # fmt: skip
    """g(σ) [m per cycle] as a periodic cubic spline on ``knots`` (segments + 1, the last = L), from the reference's
    dϕ/dσ [cycles per m] at the segments' starts ``knots[:-1]`` (module docstring, steps 1–4)."""
    rate = np.asarray(phase_rate, dtype=float)
    if rate.shape != (len(knots) - 1,) or not np.all(np.isfinite(rate)):
        raise InvalidParameter(f"dϕ/dσ: {len(knots) - 1} finite values needed, one per segment")
    # A phase spline may overshoot between sparse samples; its rate is kept at ≥ 1 % of the mean (dϕ/dσ has mean 1/L).
    speed = 1.0 / np.maximum(rate, 0.01 * float(knots[-1]) ** -1)
    v_min = settings.floor_fraction * float(np.mean(speed))
    eps = 0.25 * v_min
    floored = 0.5 * (speed + v_min + np.sqrt((speed - v_min) ** 2 + eps**2))
    spacing = float(knots[-1]) / len(rate)  # the knots are uniform in arc length up to interpolation error
    smooth = gaussian_smooth_periodic(floored, spacing, settings.smoothing)
    spline = CubicSpline(knots, np.append(smooth, smooth[0]), bc_type="periodic")
    k = _inverse_integral(spline, knots)  # ∫ dσ / g before scaling [s at 1 cycle/s]
    return CubicSpline(knots, np.append(smooth, smooth[0]) * k, bc_type="periodic")


def profile_columns(spline: CubicSpline) -> np.ndarray:
    """The spline's cubics as rows (segments, 4), highest power first, in the offset u = σ − knot."""
    return np.ascontiguousarray(spline.c.T)


def cycle_time(spline: CubicSpline, cadence: float) -> float:
    """∫ dσ / (cadence · g(σ)) [s]: the time of one cycle at the profile's speed (1 / cadence by construction)."""
    return _inverse_integral(spline, spline.x) / cadence
