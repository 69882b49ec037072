"""One tick as a telemetry row: what the loop measured, computed and sent, packed by pure functions.

The layout is ``telemetry.OFFSETS``; the loop keeps the state (σ unwrapped, timing) and passes it in.
"""

from __future__ import annotations

import numpy as np

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.law import CONTROL_MODES
from exoffc_core.control.law_kernel import LawResult
from exoffc_core.model.kinematics import foot_position
from exoffc_core.plant import PlantState
from exoffc_core.runtime.telemetry import (
    FLAG_DISARMED,
    FLAG_FAULT,
    FLAG_FROZEN,
    FLAG_PAUSED,
    FLAG_PUSHING,
    FLAG_RAMPING,
    FLAG_SATURATED,
    FLAG_STOP,
    OFFSETS,
)

_NO_OUTPUT = ("p_d", "t_hat", "n_hat", "d", "s", "gait_phase", "v_m", "F_total", "F")


def unwrap(unwrapped: float, previous: float, s: float, length: float) -> float:
    """σ continued past the path's end: ``unwrapped`` [m] plus the step from ``previous`` to ``s`` in [−L/2, L/2)."""
    step = (s - previous + 0.5 * length) % length - 0.5 * length
    return unwrapped + step


class ArcLengthUnwrap:
    """σ of successive ticks continued past the path's end (``total`` [m], None before the first)."""

    def __init__(self) -> None:
        self.total: float | None = None
        self._previous = 0.0

    def update(self, s: float, length: float) -> float:
        self.total = s if self.total is None else unwrap(self.total, self._previous, s, length)
        self._previous = s
        return self.total

    def restart(self) -> None:
        """The next σ starts the count afresh (after a pose reset)."""
        self.total = None


def faulted_row(row: np.ndarray) -> np.ndarray:
    """A copy of the last row saying the loop faulted: zero torque sent and commanded, the fault flag set."""
    out = row.copy()
    out[OFFSETS["tau"]] = 0.0
    out[OFFSETS["tau_cmd"]] = 0.0
    out[OFFSETS["flags"]] = int(row[OFFSETS["flags"]][0]) | FLAG_FAULT
    return out


def tick_flags(*, paused: bool, frozen: bool, saturated: bool, faulted: bool, pushing: bool, stop: bool,
               armed: bool, ramping: bool) -> int:  # fmt: skip
    """The row's ``flags`` bits (``telemetry.FLAG_*``)."""
    flags = (FLAG_PAUSED if paused else 0) | (FLAG_FROZEN if frozen else 0)
    flags |= (FLAG_SATURATED if saturated else 0) | (FLAG_FAULT if faulted else 0)
    flags |= FLAG_PUSHING if pushing else 0
    flags |= (FLAG_STOP if stop else 0) | (0 if armed else FLAG_DISARMED)
    flags |= FLAG_RAMPING if ramping else 0
    return flags


_AT = {name: sl.start for name, sl in OFFSETS.items()}
"""Each field's first column (pack_row writes scalars: faster than slices of small arrays)."""
_MODE_INDEX = {mode: float(i) for i, mode in enumerate(CONTROL_MODES)}


def pack_row(
    row: np.ndarray, *, tick: int, state: PlantState, qd: np.ndarray, tau: np.ndarray, out: LawResult | None,
    s_unwrapped: float | None, controller: AdaptiveFFC, true_theta: np.ndarray | None, arm_scale: float,
    faults: int, latched: int, flags: int, period: float, period_error: float, overruns: int, compute: float,
    achieved_speed: float,
) -> None:  # fmt: skip
    """Fill ``row`` (``telemetry.ROW_WIDTH``) with one tick; ``out`` is the compiled law's result. Without a
    controller output (paused, faulted) the path quantities are NaN rather than repeated, and the foot is
    computed from the measured q."""
    o, ctrl = _AT, controller
    q = state.q
    row[o["t"]] = state.t
    row[o["tick"]] = tick
    row[o["q"]], row[o["q"] + 1] = q[0], q[1]
    row[o["qd"]], row[o["qd"] + 1] = qd[0], qd[1]
    if out is not None:
        r = out
        row[o["foot"]], row[o["foot"] + 1] = r.foot_x, r.foot_y
        row[o["p_d"]], row[o["p_d"] + 1] = r.px, r.py
        row[o["t_hat"]], row[o["t_hat"] + 1] = r.tx, r.ty
        row[o["n_hat"]], row[o["n_hat"] + 1] = r.ty, -r.tx
        row[o["d"]], row[o["s"]], row[o["gait_phase"]] = r.d, s_unwrapped, ctrl.path.gait_phase(r.s)
        row[o["v_m"]], row[o["v_m"] + 1] = r.v_t, r.v_n
        row[o["F_total"]], row[o["F_total"] + 1] = r.field_t, r.field_n
        row[o["F"]], row[o["F"] + 1] = r.force_t, r.force_n
        row[o["tau_cmd"]], row[o["tau_cmd"] + 1] = r.tau_hip, r.tau_knee
    else:
        for name in _NO_OUTPUT:
            row[OFFSETS[name]] = np.nan
        row[OFFSETS["foot"]] = foot_position(ctrl.path.l1, ctrl.path.l2, q)
        row[OFFSETS["tau_cmd"]] = 0.0
    row[o["tau"]], row[o["tau"] + 1] = tau[0], tau[1]
    tau_p = state.tau_patient
    if tau_p is None:
        row[o["tau_patient"]] = row[o["tau_patient"] + 1] = 0.0
    else:
        row[o["tau_patient"]], row[o["tau_patient"] + 1] = tau_p[0], tau_p[1]
    row[OFFSETS["a_hat"]] = ctrl.law_parameters()  # what ``a_hat`` reports: the true a in mode "known"
    row[OFFSETS["a_true"]] = true_theta if true_theta is not None else np.nan
    row[o["mode"]] = _MODE_INDEX[ctrl.mode]
    row[o["assistance"]] = ctrl.assistance
    row[o["tunnel_half_width"]] = ctrl.effective_gains.tunnel_half_width
    row[o["compensation"]] = ctrl.compensation_level
    row[o["arm_scale"]] = arm_scale
    row[o["faults"]] = faults
    row[o["latched"]] = latched
    row[o["flags"]] = flags
    row[o["period"]] = period
    row[o["period_error"]] = period_error
    row[o["overruns"]] = overruns
    row[o["compute"]] = compute
    row[o["speed_factor"]] = achieved_speed
