"""Simulation records and the per-cycle figures computed from them.

A gait cycle is one lap of the phase σ around the path: cycle k spans the samples where the
unwrapped σ lies in [σ₀ + k L, σ₀ + (k+1) L).
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

CSV_COLUMNS = (
    "t_s", "q1_rad", "q2_rad", "qd1_rad_s", "qd2_rad_s", "foot_x_m", "foot_y_m", "d_m", "s_m", "v_t_m_s",
    "F_t_N", "F_n_N", "tau1_Nm", "tau2_Nm", "tau1_cmd_Nm", "tau2_cmd_Nm", *[f"a_hat{i}" for i in range(1, 9)],
)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class SimulationResult:
    """Time series of one closed-loop run (arrays share their first axis, one row per sample)."""

    t: np.ndarray
    """[s], shape (N,)."""
    q: np.ndarray
    """[rad], shape (N, 2)."""
    qd: np.ndarray
    """[rad/s], shape (N, 2)."""
    foot: np.ndarray
    """[m], shape (N, 2)."""
    d: np.ndarray
    """Signed distance to the path [m], shape (N,)."""
    s: np.ndarray
    """Unwrapped phase σ [m], shape (N,)."""
    v_t: np.ndarray
    """Tangential foot speed [m/s], shape (N,)."""
    F_total: np.ndarray
    """Field force (F_t, F_n) in O_p [N], shape (N, 2)."""
    tau: np.ndarray
    """Torque applied [N·m], shape (N, 2)."""
    tau_cmd: np.ndarray
    """Torque commanded before any limit [N·m], shape (N, 2)."""
    a_hat: np.ndarray
    """Estimate â, shape (N, 8)."""
    path_length: float
    """L [m]."""
    fault: str | None = None
    """The first latched safety fault of the run (zero torque from then on), None if none."""

    def cycle_index(self) -> np.ndarray:
        """Cycle number of each sample, shape (N,)."""
        return np.floor((self.s - self.s[0]) / self.path_length).astype(int)

    def cycles(self) -> list[dict[str, float]]:
        """Per completed cycle: start, duration, RMS |d|, max |d|, peak |τ_cmd| per joint, time limited."""
        idx = self.cycle_index()
        out = []
        dt = np.diff(self.t, append=self.t[-1])
        limited = np.any(np.abs(self.tau_cmd - self.tau) > 1e-9, axis=1)
        for k in range(int(idx.max())):
            m = idx == k
            if not np.any(m):
                continue
            out.append(
                {
                    "cycle": k,
                    "start_s": float(self.t[m][0]),
                    "duration_s": float(self.t[idx == k + 1][0] - self.t[m][0])
                    if np.any(idx == k + 1)
                    else float("nan"),
                    "rms_d_m": float(np.sqrt(np.mean(self.d[m] ** 2))),
                    "max_abs_d_m": float(np.max(np.abs(self.d[m]))),
                    "peak_tau1_cmd_Nm": float(np.max(np.abs(self.tau_cmd[m, 0]))),
                    "peak_tau2_cmd_Nm": float(np.max(np.abs(self.tau_cmd[m, 1]))),
                    "limited_s": float(np.sum(dt[m][limited[m]])),
                }
            )
        return out

    def summary(self) -> dict[str, float]:
        """d(0), final |d|, RMS d over the last complete cycle, last cycle time, peak |τ| (applied and
        commanded) per joint, and the time the torque limit was engaged [s]."""
        cyc = self.cycles()
        last = cyc[-1] if cyc else None
        return {
            "d0_m": float(self.d[0]),
            "final_abs_d_m": float(abs(self.d[-1])),
            "rms_d_last_cycle_m": last["rms_d_m"] if last else float("nan"),
            "cycle_time_s": last["duration_s"] if last else float("nan"),
            "cycles_completed": float(len(cyc)),
            "peak_tau1_Nm": float(np.max(np.abs(self.tau[:, 0]))),
            "peak_tau2_Nm": float(np.max(np.abs(self.tau[:, 1]))),
            "peak_tau1_cmd_Nm": float(np.max(np.abs(self.tau_cmd[:, 0]))),
            "peak_tau2_cmd_Nm": float(np.max(np.abs(self.tau_cmd[:, 1]))),
            "limited_s": float(np.sum(np.any(np.abs(self.tau_cmd - self.tau) > 1e-9, axis=1)) * (self.t[1] - self.t[0]))
            if len(self.t) > 1
            else 0.0,
        }

    def write_csv(self, path: str | Path) -> None:
        """One row per sample, columns ``CSV_COLUMNS`` (SI units, angles in radians)."""
        table = np.column_stack(
            [
                self.t,
                self.q,
                self.qd,
                self.foot,
                self.d,
                self.s,
                self.v_t,
                self.F_total,
                self.tau,
                self.tau_cmd,
                self.a_hat,
            ]
        )
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(CSV_COLUMNS)
            w.writerows([[f"{x:.9g}" for x in row] for row in table])
