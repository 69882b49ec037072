"""The joint velocity q̇ the law gets each tick: the device's own, or estimated from q."""

from __future__ import annotations

import numpy as np

from exoffc_core.control.velocity import VelocityEstimator


class JointVelocity:
    """q̇ for one tick from that tick's sensor reading.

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
        self._q_bad = False

    @property
    def cutoff_hz(self) -> float:
        return self.estimator.cutoff_hz

    def reset(self, q: np.ndarray | None = None) -> None:
        """Forget the past (after a pose reset): the next estimate starts from ``q`` at rest."""
        self.estimator.reset(q)

    def update(self, q: np.ndarray, device_qd: np.ndarray | None) -> np.ndarray:
        """q̇ [rad/s], shape (2,), for angles ``q`` [rad] and the device's q̇ (None if it has none)."""
        finite = bool(np.all(np.isfinite(q)))
        if device_qd is not None:
            qd = np.asarray(device_qd, dtype=float)
        elif finite:
            if self._q_bad:
                self.estimator.reset(q)
            qd = self.estimator.update(q)
        else:
            qd = np.full(2, np.nan)
        self._q_bad = not finite
        return qd
