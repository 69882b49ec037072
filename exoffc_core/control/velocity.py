"""Joint velocity from encoder positions: backward difference, then a first-order low-pass.

The same estimator runs for the simulated leg and for hardware. With sample period T and
cutoff f_c, q̇_k = q̇_{k−1} + α ((q_k − q_{k−1}) / T − q̇_{k−1}), α = T / (T + τ_f),
τ_f = 1 / (2π f_c). Its delay at low frequency is τ_f + T/2 (1.3 ms for the default 200 Hz at
1 kHz); it attenuates the quantization noise of the difference, ±res/T, by about α.
"""

from __future__ import annotations

import math

import numpy as np

from exoffc_core.control.velocity_kernel import RATE_STATE, estimate_rate, reset_rate
from exoffc_core.errors import InvalidParameter


class VelocityEstimator:
    """Filtered backward difference of joint angles.

    Args:
        period: Sample period T [s].
        cutoff_hz: Low-pass cutoff f_c [Hz].
    """

    def __init__(self, period: float, cutoff_hz: float = 200.0) -> None:
        if not (period > 0 and math.isfinite(period)):
            raise InvalidParameter(f"period must be a positive time [s], got {period!r}")
        if not (0.0 < cutoff_hz < 0.5 / period):
            raise InvalidParameter(f"cutoff_hz must be in (0, {0.5 / period:g}) Hz (Nyquist), got {cutoff_hz!r}")
        self.period = period
        self.cutoff_hz = cutoff_hz
        tau_f = 1.0 / (2 * math.pi * cutoff_hz)
        self.alpha = period / (period + tau_f)
        self.delay = tau_f + 0.5 * period
        """Low-frequency delay of the estimate [s]."""
        self.reset()

    def reset(self, q: np.ndarray | None = None, qd: np.ndarray | None = None) -> None:
        """Forget the past; start from angles q [rad] and rate qd [rad/s] (default zero)."""
        self.state = np.zeros(RATE_STATE)
        """The compiled estimator's state (``velocity_kernel``): last q, the estimate, whether a q is held."""
        if q is not None:
            q = np.asarray(q, dtype=float)
            reset_rate(self.state, float(q[0]), float(q[1]), True)
        if qd is not None:
            self.state[2:4] = np.asarray(qd, dtype=float)

    def update(self, q: np.ndarray) -> np.ndarray:
        """Feed one sample of angles [rad]; returns the rate estimate [rad/s], shape (2,) (``velocity_kernel``)."""
        q = np.asarray(q, dtype=float)
        return np.array(estimate_rate(self.state, float(q[0]), float(q[1]), self.period, self.alpha))
