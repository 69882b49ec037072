"""Per-gait-cycle metrics of N legs at once: ``metrics.CycleTracker``'s rules on arrays of shape (N,).

A cycle is one forward lap of the unwrapped phase σ from the first served tick's σ₀ (see
``metrics``); per completed cycle: RMS and peak |d|, the fraction of ticks in the tunnel, the
robot's and the patient's positive work per joint, the assistance ratio and ‖â − a‖ at the
cycle's last tick. Only ticks where the controller served the leg count, as in the single-leg
loop. Completed cycles go into (N, C) arrays, NaN where a leg completed fewer.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class BatchCycles(NamedTuple):
    """Completed cycles per leg; arrays of shape (N, C) ((N, C, 2) per joint), NaN-padded."""

    t_start: np.ndarray
    """Loop time of the cycle's first tick [s]."""
    duration: np.ndarray
    """[s]."""
    rms_abs_d: np.ndarray
    """[m]."""
    peak_abs_d: np.ndarray
    """[m]."""
    fraction_in_tunnel: np.ndarray
    """Ticks with |d| ≤ D_t over ticks, in [0, 1]."""
    robot_positive_work: np.ndarray
    """Σ max(0, τ_j q̇_j) dt per joint [J], shape (N, C, 2)."""
    patient_positive_work: np.ndarray
    """Σ max(0, τ_patient,j q̇_j) dt per joint [J], shape (N, C, 2)."""
    assistance_ratio: np.ndarray
    """Robot / (robot + patient) positive work; NaN when both are 0."""
    a_hat_error: np.ndarray
    """‖â − a‖ at the cycle's last tick."""
    field_level: np.ndarray
    """The field's level over the cycle's ticks, mean, in [0, 1] (1 unless progressive assistance moved it)."""


_SCALARS = ("t_start", "duration", "rms_abs_d", "peak_abs_d", "fraction_in_tunnel", "assistance_ratio", "a_hat_error",
            "field_level")  # fmt: skip
_JOINTS = ("robot_positive_work", "patient_positive_work")


class CycleFigures(NamedTuple):
    """One leg's completed cycle as ``control.progression`` reads it."""

    cycle: int
    rms_abs_d: float
    peak_abs_d: float


class CycleAccumulator:
    """Feeds on one tick of N legs at a time (``update``); ``result`` gives the completed cycles.

    Args:
        n: N.
        path_length: L per leg [m], shape (N,).
        tunnel_half_width: D_t [m].
        theta: True parameters a per leg, shape (N, 8).
    """

    # Running sums of the cycle in progress, per leg (``_begin`` zeroes them where a cycle starts).
    n: np.ndarray
    sum_d2: np.ndarray
    peak: np.ndarray
    n_in: np.ndarray
    level_sum: np.ndarray
    w_robot: np.ndarray
    w_patient: np.ndarray

    def __init__(self, n: int, path_length: np.ndarray, tunnel_half_width: float, theta: np.ndarray) -> None:
        self.L, self.D_t, self.theta = path_length, tunnel_half_width, theta
        self.s0 = np.full(n, np.nan)
        self.k = np.zeros(n, np.int64)
        self.t_start = np.full(n, np.nan)
        self.last_a = np.zeros((n, 8))
        self._begin(np.ones(n, bool), np.nan)
        self.cols = 4
        self.out = {name: np.full((n, self.cols), np.nan) for name in _SCALARS}
        self.out.update({name: np.full((n, self.cols, 2), np.nan) for name in _JOINTS})

    def _begin(self, legs: np.ndarray, t: float) -> None:
        def zero(name: str, shape: tuple[int, ...] = ()) -> None:
            old = getattr(self, name, None)
            fresh = np.zeros((len(legs), *shape))
            setattr(self, name, fresh if old is None else np.where(legs.reshape(-1, *([1] * len(shape))), fresh, old))

        self.t_start = np.where(legs, t, self.t_start)
        for name in ("n", "sum_d2", "peak", "n_in", "level_sum"):
            zero(name)
        zero("w_robot", (2,))
        zero("w_patient", (2,))

    def update(self, ok: np.ndarray, t: float, dt: float, s: np.ndarray, d: np.ndarray, tau: np.ndarray,
               qd: np.ndarray, tau_patient: np.ndarray, a_hat: np.ndarray,
               level: np.ndarray | float = 1.0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """One tick: legs where ``ok`` (served by the controller) with unwrapped σ ``s`` [m] and d [m], shapes (N,);
        τ sent, estimated q̇, the patient's torque, shapes (N, 2); â after the tick, shape (N, 8); the field's
        level of the tick, (N,) or one for all.

        Returns the legs whose cycle this tick completed and those cycles' indices (``out``'s columns).
        """
        finished, index = np.empty(0, np.int64), np.empty(0, np.int64)
        anchor = ok & np.isnan(self.s0)
        if anchor.any():
            self.s0 = np.where(anchor, s, self.s0)
            self._begin(anchor, t)
        with np.errstate(invalid="ignore"):
            x = (s - self.s0) / self.L
            lap = ok & ~anchor & (x >= self.k + 1) & (x < np.inf)
        if lap.any():
            finished = np.flatnonzero(lap)
            index = self.k[finished].copy()
            self._finish(finished, t)
            self.k = np.where(lap, np.floor(np.where(lap, x, 0.0)).astype(np.int64), self.k)
            self._begin(lap, t)
        ad = np.abs(d)
        self.n = self.n + ok
        self.sum_d2 = self.sum_d2 + np.where(ok, d * d, 0.0)
        self.peak = np.where(ok & ((ad > self.peak) | np.isnan(ad)), ad, self.peak)
        self.n_in = self.n_in + (ok & (ad <= self.D_t))
        self.level_sum = self.level_sum + np.where(ok, level, 0.0)
        for name, torque in (("w_robot", tau), ("w_patient", tau_patient)):
            p = torque * qd
            setattr(self, name, getattr(self, name) + np.where(ok[:, None] & (p > 0.0), p * dt, 0.0))
        self.last_a = np.where(ok[:, None], a_hat, self.last_a)
        return finished, index

    def _finish(self, legs: np.ndarray, t_next: float) -> None:
        k = self.k[legs]
        if k.max() >= self.cols:
            grow = int(k.max()) + 1
            self.out = {name: np.concatenate([v, np.full((len(v), grow, *v.shape[2:]), np.nan)], axis=1)
                        for name, v in self.out.items()}  # fmt: skip
            self.cols += grow
        robot, patient = self.w_robot[legs], self.w_patient[legs]
        total = robot.sum(axis=1) + patient.sum(axis=1)
        e = self.last_a[legs] - self.theta[legs]
        n = self.n[legs]
        with np.errstate(invalid="ignore", divide="ignore"):
            values = {
                "t_start": self.t_start[legs],
                "duration": t_next - self.t_start[legs],
                "rms_abs_d": np.sqrt(self.sum_d2[legs] / n),
                "peak_abs_d": self.peak[legs],
                "fraction_in_tunnel": self.n_in[legs] / n,
                "assistance_ratio": np.where(total > 0.0, robot.sum(axis=1) / total, np.nan),
                "a_hat_error": np.sqrt(np.sum(e * e, axis=1)),
                "field_level": self.level_sum[legs] / n,
                "robot_positive_work": robot,
                "patient_positive_work": patient,
            }
        for name, v in values.items():
            self.out[name][legs, k] = v

    def figures(self, leg: int, cycle: int) -> CycleFigures:
        """What progressive assistance reads of leg ``leg``'s completed cycle ``cycle``."""
        return CycleFigures(cycle, float(self.out["rms_abs_d"][leg, cycle]), float(self.out["peak_abs_d"][leg, cycle]))

    def result(self) -> BatchCycles:
        used = np.flatnonzero(~np.all(np.isnan(self.out["rms_abs_d"]), axis=0))
        c = int(used[-1]) + 1 if used.size else 0
        return BatchCycles(**{name: v[:, :c].copy() for name, v in self.out.items()})
