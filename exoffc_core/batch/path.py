"""The spline tables of N legs' desired paths, stacked for the compiled law (``model.path_kernels``).

Each leg has its own reference path (paths are built per (l1, l2)); their periodic cubic
splines all have ``ARC_SAMPLES`` segments, so the spline tables of the distinct paths stack
into flat arrays indexed by (the leg's path, segment): legs of equal lengths share a table. A
leg's rows are its path's own ``GaitPath.spline_table``, so the batched law tracks each leg with
the very arithmetic of the single-leg one. The global ``project`` (only at the start of a run)
stays per leg: it is done once, when the batch is built.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from exoffc_core.model.gait_path import GaitPath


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
        coef = np.concatenate([p.spline_table[0] for p in unique.values()])
        knots = np.concatenate([p.spline_table[1] for p in unique.values()])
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
