"""The control law for N legs: ``control.law_kernel.leg_law`` for each leg, in one compiled loop
(``batch.kernels``; Eq. 19–36, docs/formulation.md §Control and adaptation).

It covers what the simulated leg's loop runs by default: mode "adaptive", assistance and
compensation levels 1, no gain ramp in progress. A leg gets the single-leg law's numbers exactly:
the same compiled function computes both.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from exoffc_core.batch import kernels as batch_kernels
from exoffc_core.batch.path import BatchPaths, BatchProjection
from exoffc_core.control.gains import FieldGains
from exoffc_core.control.law import ControlSettings
from exoffc_core.control.law_kernel import law_gains


class BatchLawOutput(NamedTuple):
    """One evaluation of the law for N legs."""

    tau: np.ndarray
    """τ = Jᵀ R F (+ knee guard) [N·m], shape (N, 2)."""
    a_hat_dot: np.ndarray
    """â̇ (Eq. 33 with the gain set's guards and box projection), shape (N, 8)."""
    projection: BatchProjection
    v_t: np.ndarray
    """Tangential foot speed [m/s], shape (N,)."""
    v_n: np.ndarray
    """Normal foot speed ḋ [m/s], shape (N,)."""


def control_law_batch(
    q: np.ndarray,
    qd: np.ndarray,
    s_prev: np.ndarray,
    a_hat: np.ndarray,
    l1: np.ndarray,
    l2: np.ndarray,
    paths: BatchPaths,
    gains: FieldGains,
    first: bool,
    max_phase_step: float = 0.01,
    exact_frame: bool = True,
) -> BatchLawOutput:
    """The law for N legs (``control.law.control_law``, mode "adaptive", levels 1).

    Args:
        q: Joint angles [rad], shape (N, 2).
        qd: Joint rates [rad/s], shape (N, 2).
        s_prev: Phase σ [m] to continue from, shape (N,); on the ``first`` call, the phase of the
            global projection itself (no Newton step is taken from it).
        a_hat: Estimates â, shape (N, 8).
        l1: Thigh lengths [m], shape (N,).
        l2: Shank lengths [m], shape (N,).
        paths: The legs' paths.
        gains: The gain set of every leg.
        first: True on the first tick of a run.
        max_phase_step: Bound on |Δσ| per sample [m].
        exact_frame: Exact rotating-frame term (True) or the paper's Ω = 0.
    """
    # The single-leg settings' own rule (mode "adaptive", levels 1, no ramp): the same switches, not a copy.
    switches, _ = ControlSettings(
        paths.paths[0], gains, exact_frame=exact_frame, max_phase_step=max_phase_step
    ).switches()
    tau, a_dot, proj, v = batch_kernels.law(q, qd, s_prev, a_hat, l1, l2, paths.kernel_tables, not first,
                                            law_gains(gains), switches)  # fmt: skip
    return BatchLawOutput(tau, a_dot, BatchProjection(*proj), v[0], v[1])
