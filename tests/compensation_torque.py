"""The joint torque the model compensation applies, read back from a loop's telemetry (the tests of yielding)."""

from __future__ import annotations

import numpy as np

from exoffc_core.model.kinematics import jacobian
from exoffc_core.runtime.telemetry import column

COLUMNS = ("t", "d", "q", "F_total", "t_hat", "n_hat", "tau_cmd", "a_hat", "compensation")


def telemetry_window(history: np.ndarray, l1: float, l2: float) -> dict[str, np.ndarray]:
    """The columns of ``history`` the tests read, and ``compensation_torque`` [N·m], (k, 2): λ W â = τ_cmd − Jᵀ R
    F_total, the commanded torque less the field's (the knee guard, zero on these runs, aside)."""
    w = {name: column(history, name) for name in COLUMNS}
    force = w["t_hat"] * w["F_total"][:, :1] + w["n_hat"] * w["F_total"][:, 1:]
    jt_f = np.array([jacobian(l1, l2, q).T @ f for q, f in zip(w["q"], force)])
    w["compensation_torque"] = w["tau_cmd"] - jt_f
    return w


def rms_torque(torque: np.ndarray) -> float:
    """RMS of |τ| [N·m] over the rows of ``torque`` (k, 2)."""
    return float(np.sqrt(np.mean(np.sum(torque**2, axis=1))))
