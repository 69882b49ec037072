"""The joint velocity q̇ the law gets each tick: the device's own, or estimated from q."""

from __future__ import annotations

import math

import numpy as np

from exoffc_core.control.velocity import VelocityEstimator
from exoffc_core.control.velocity_kernel import joint_rate


class JointVelocity:
    """q̇ for one tick from that tick's sensor reading (``velocity_kernel.joint_rate``, which the loop's
    compiled tick calls on the same ``state``).

    A device that measures q̇ does so on its own clock: its value is taken as it is, since
    differencing the host's irregular samples of a free-running device would read a tick that saw
    no new frame as a jolt. Otherwise ``VelocityEstimator`` differentiates q; it restarts when q
    comes back after non-finite readings (no derivative across the gap), and q̇ is NaN while q is
    not finite.

    Args:
        period: Sample period T [s].
        cutoff_hz: The estimator's low-pass cutoff [Hz].
    """

    def __init__(self, period: float, cutoff_hz: float) -> None:
        self.estimator = VelocityEstimator(period, cutoff_hz)

    @property
    def cutoff_hz(self) -> float:
        return self.estimator.cutoff_hz

    @property
    def state(self) -> np.ndarray:
        """The estimator's state (``velocity_kernel.RATE_STATE`` floats), updated in place."""
        return self.estimator.state

    def reset(self, q: np.ndarray | None = None) -> None:
        """Forget the past (after a pose reset): the next estimate starts from ``q`` at rest."""
        self.estimator.reset(q)

    def update(self, q: np.ndarray, device_qd: np.ndarray | None) -> np.ndarray:
        """q̇ [rad/s], shape (2,), for angles ``q`` [rad] and the device's q̇ (None if it has none)."""
        e = self.estimator
        device = device_qd is not None
        d0, d1 = (float(device_qd[0]), float(device_qd[1])) if device else (math.nan, math.nan)  # type: ignore[index]
        return np.array(joint_rate(e.state, float(q[0]), float(q[1]), device, d0, d1, e.period, e.alpha))
