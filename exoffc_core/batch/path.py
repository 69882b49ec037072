"""Projection of N feet onto N desired paths at once (``gait_path`` vectorized over a leading leg axis).

Each leg has its own reference path (paths are built per (l1, l2)); their periodic cubic
splines all have ``ARC_SAMPLES`` segments, so the spline tables of the distinct paths stack
into flat arrays indexed by (the leg's path, segment): legs of equal lengths share a table.
``frame`` and ``track`` are ``GaitPath._frame`` and
``GaitPath.track`` (Newton on ½|P − C(σ)|² from the last σ, ``NEWTON_ITERATIONS`` steps at most,
each leg stopping at its own convergence, |Δσ| bounded per call) with the same formulas in the
same order, so a leg gets the single-leg projection to rounding. The global ``project`` (only at
the start of a run) stays per leg: it is done once, when the batch is built.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from exoffc_core.model.gait_path import MIN_FOCUS, NEWTON_ITERATIONS, GaitPath


class BatchProjection(NamedTuple):
    """Closest points of N feet on their paths and the path frames O_p there (arrays of shape (N,))."""

    s: np.ndarray
    """σ of P_d [m], wrapped into [0, L)."""
    px: np.ndarray
    """P_d, x [m]."""
    py: np.ndarray
    """P_d, y [m]."""
    tx: np.ndarray
    """t̂, x."""
    ty: np.ndarray
    """t̂, y (n̂ = (t_y, −t_x))."""
    d: np.ndarray
    """Signed distance n̂·(P − P_d) [m]."""
    kappa: np.ndarray
    """Signed curvature at P_d [1/m]."""
    speed: np.ndarray
    """|dC/dσ| at P_d."""


class BatchPaths:
    """The spline tables of N paths, stacked (read-only arrays; ``length``: L per leg [m], shape (N,)).

    Args:
        paths: One ``GaitPath`` per leg (the same object may repeat).
    """

    paths: tuple[GaitPath, ...]
    length: np.ndarray
    _h: np.ndarray
    _n: int
    _coef: np.ndarray
    _knots: np.ndarray
    _seg_base: np.ndarray
    _knot_base: np.ndarray

    def __init__(self, paths: Sequence[GaitPath]) -> None:
        paths = tuple(paths)
        n_seg = {p.segment_count for p in paths}
        if len(n_seg) != 1:
            raise ValueError(f"every path needs the same number of spline segments, got {sorted(n_seg)}")
        (n,) = n_seg
        # One table per distinct path (legs of equal lengths share one), indexed per leg.
        unique = {id(p): p for p in paths}
        slot = {key: u for u, key in enumerate(unique)}
        which = np.array([slot[id(p)] for p in paths])
        # GaitPath keeps its spline as per-segment Python floats (its scalar hot path); they are read
        # here once, so both loops evaluate the very same coefficients.
        coef = np.array([p.segment_coefficients for p in unique.values()], dtype=float).reshape(len(unique) * n, 8)
        knots = np.array([p.knots for p in unique.values()], dtype=float).reshape(-1)
        fields = {
            "paths": paths,
            "length": np.array([p.length for p in paths]),
            "_h": np.array([p.segment_length for p in paths]),
            "_n": n,
            "_coef": coef,
            "_knots": knots,
            "_seg_base": which * n,
            "_knot_base": which * (n + 1),
        }
        for name, v in fields.items():
            if isinstance(v, np.ndarray):
                v.setflags(write=False)
            setattr(self, name, v)
        self.kernel_tables = (
            np.ascontiguousarray(coef), np.ascontiguousarray(knots), self._seg_base.astype(np.int64),
            self._knot_base.astype(np.int64), n, self._h.astype(float), self.length.astype(float),
        )  # fmt: skip
        """What ``batch_kernels.law`` reads of the paths: (coef, knots, segment base, knot base, segments, h, L)."""

    def __len__(self) -> int:
        return len(self.paths)

    def select(self, legs: np.ndarray | Sequence[int]) -> BatchPaths:
        """The tables of a subset of legs (indices into this batch)."""
        return BatchPaths([self.paths[int(i)] for i in legs])

    def _wrap(self, s: np.ndarray) -> np.ndarray:
        """σ mod L (Python's ``%``); np.mod only where σ left [0, L), since it costs as much as ten products."""
        out = np.array(s, dtype=float)
        leave = np.flatnonzero(~((out >= 0.0) & (out < self.length)))
        if leave.size:
            out[leave] = np.mod(out[leave], self.length[leave])
        return out

    def _eval(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """C, C', C'' at σ (wrapped) per leg: ``GaitPath._segment`` and ``_eval``, six arrays (N,)."""
        n, knots = self._n, self._knots
        s = self._wrap(s)
        i = np.minimum((s / self._h).astype(np.int64), n - 1)
        kb = self._knot_base
        while True:  # a few passes at most: the knots are nearly uniform
            down = (i > 0) & (s < knots[kb + i])
            if not down.any():
                break
            i = i - down
        while True:
            up = (i < n - 1) & (s >= knots[kb + i + 1])
            if not up.any():
                break
            i = i + up
        u = s - knots[kb + i]
        c = self._coef[self._seg_base + i]
        a0, a1, a2, a3, b0, b1, b2, b3 = c.T
        x = ((a0 * u + a1) * u + a2) * u + a3
        y = ((b0 * u + b1) * u + b2) * u + b3
        dx = (3 * a0 * u + 2 * a1) * u + a2
        dy = (3 * b0 * u + 2 * b1) * u + b2
        return x, y, dx, dy, 6 * a0 * u + 2 * a1, 6 * b0 * u + 2 * b1

    def frame(self, fx: np.ndarray, fy: np.ndarray, s: np.ndarray) -> BatchProjection:
        """The path frame at σ [m] for feet (fx, fy) [m] (``GaitPath._frame``), arrays (N,)."""
        x, y, dx, dy, ddx, ddy = self._eval(s)
        sp = np.hypot(dx, dy)
        tx, ty = dx / sp, dy / sp
        kappa = -(dx * ddy - dy * ddx) / sp**3
        d = ty * (fx - x) - tx * (fy - y)
        return BatchProjection(self._wrap(s), x, y, tx, ty, d, kappa, sp)

    def track(self, fx: np.ndarray, fy: np.ndarray, s_prev: np.ndarray, max_step: float) -> BatchProjection:
        """Closest points continuing the phases ``s_prev`` [m] (``GaitPath.track``), |Δσ| ≤ ``max_step`` [m]."""
        s0 = s_prev
        s = s0
        lo, hi = s0 - max_step, s0 + max_step
        done = np.zeros(s0.shape, dtype=bool)
        for _ in range(NEWTON_ITERATIONS):
            x, y, dx, dy, ddx, ddy = self._eval(s)
            ex, ey = fx - x, fy - y
            grad = ex * dx + ey * dy
            sp2 = dx * dx + dy * dy
            hess = np.maximum(sp2 - (ex * ddx + ey * ddy), MIN_FOCUS * sp2)
            s_new = np.minimum(np.maximum(s + grad / hess, lo), hi)
            converged = np.abs(s_new - s) < 1e-12
            s = np.where(done, s, s_new)  # a leg that converged stops, as the scalar loop breaks
            done = done | converged
            if done.all():
                break
        return self.frame(fx, fy, s)
