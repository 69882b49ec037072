"""Closed-loop simulation of the leg under the controller, two kinds (docs/simulate.md).

- ``simulate_continuous``: plant, control law and adaptation as one ODE in the state
  (q, q̇, σ, â), integrated by a stiff-capable scipy solver (LSODA by default): the study the
  paper's very stiff gains need. The phase σ is a state: σ̇ = (the law's σ̇) + k_σ·(σ_proj − σ),
  where σ_proj is the projection continued from σ, so the right-hand side depends on the state only.
- ``simulate_sampled``: the controller runs at ``rate_hz`` with zero-order-hold torque; the plant
  is integrated between samples by classical RK4 with ``substeps`` steps per sample
  (``plant_kernels.rk4_period``, the plant of every loop): what hardware sees. Its ticks are compiled
  (``sampled_kernel.sampled_ticks``), all of them in one call without a patient torque.

Both accept ``patient_torque(t, q, q̇) -> τ_patient`` [N·m], added to the controller's torque: in the
ODE at every evaluation; in the sampled loop held over each RK4 substep from its start.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.integrate import solve_ivp

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import FieldGains
from exoffc_core.control.law import ControlSettings, Mode, control_law, project_rate_to_bounds, start_phase
from exoffc_core.control.law_kernel import law_gains
from exoffc_core.errors import InvalidParameter, SimulationFailed
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.leg_model import LegModel, forward_dynamics
from exoffc_core.safety.supervise import ARM_RAMP_S, CORE_BITS, SafetyLimits
from exoffc_core.safety.supervised_law import step_events
from exoffc_core.safety.supervised_step_kernel import EVENT_IN
from exoffc_core.safety.supervisor import LoopSupervisor
from exoffc_core.sim.plant_kernels import rk4_period
from exoffc_core.sim.results import SimulationResult
from exoffc_core.sim.sampled_kernel import PHASE_STATE, sampled_ticks

PatientTorque = Callable[[float, np.ndarray, np.ndarray], np.ndarray]
PHASE_PULL = 200.0
"""k_σ [1/s]: how fast the phase state σ follows the projection in the continuous study."""


def _check_lengths(leg: LegModel, path: GaitPath) -> None:
    for name, a, b in (("l1", leg.l1, path.l1), ("l2", leg.l2, path.l2)):
        if abs(a - b) > 1e-9:
            raise InvalidParameter(f"the leg's {name} = {a} m does not match the path's {name} = {b} m")


def _wrap(x: float, period: float) -> float:
    return (x + 0.5 * period) % period - 0.5 * period


def simulate_continuous(
    leg: LegModel,
    path: GaitPath,
    gains: FieldGains,
    q0: np.ndarray,
    duration: float,
    qd0: np.ndarray | None = None,
    mode: Mode = "adaptive",
    a_hat0: np.ndarray | None = None,
    exact_frame: bool = True,
    patient_torque: PatientTorque | None = None,
    method: str = "LSODA",
    rtol: float = 1e-7,
    atol: float = 1e-9,
    output_rate_hz: float = 500.0,
) -> SimulationResult:
    """Continuous-time closed loop (any gain set). Returns samples at ``output_rate_hz``."""
    _check_lengths(leg, path)
    theta = leg.theta
    a0 = np.zeros(8) if a_hat0 is None else np.asarray(a_hat0, dtype=float)
    if mode == "known":
        a0 = theta.copy()
    settings = ControlSettings(path, gains, mode, exact_frame, max_phase_step=0.05)
    q0 = np.asarray(q0, dtype=float)
    qd0 = np.zeros(2) if qd0 is None else np.asarray(qd0, dtype=float)
    s0 = path.project(leg.foot(q0)).s

    def evaluate(t: float, y: np.ndarray):
        q, qd, s, a_hat = y[0:2], y[2:4], y[4], y[5:13]
        out = control_law(q, qd, s % path.length, a_hat, settings)
        tau_p = np.zeros(2) if patient_torque is None else np.asarray(patient_torque(t, q, qd))
        return out, tau_p

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        out, tau_p = evaluate(t, y)
        qdd = forward_dynamics(theta, leg.l1, y[0:2], y[2:4], out.tau + tau_p)
        s_dot = out.s_dot + PHASE_PULL * _wrap(out.projection.s - y[4] % path.length, path.length)
        a_dot = project_rate_to_bounds(y[5:13], out.a_hat_dot, gains)
        return np.concatenate([y[2:4], qdd, [s_dot], a_dot])

    y0 = np.concatenate([q0, qd0, [s0], a0])
    t_eval = np.arange(0.0, duration + 1e-12, 1.0 / output_rate_hz)
    sol = solve_ivp(rhs, (0.0, duration), y0, method=method, t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise SimulationFailed(f"continuous simulation failed at t = {sol.t[-1]:.4f} s: {sol.message}")
    rows = [evaluate(t, y) for t, y in zip(sol.t, sol.y.T)]
    outs = [r[0] for r in rows]
    tau = np.array([o.tau for o in outs])
    return SimulationResult(
        t=sol.t,
        q=sol.y[0:2].T.copy(),
        qd=sol.y[2:4].T.copy(),
        foot=np.array([o.foot for o in outs]),
        d=np.array([o.projection.d for o in outs]),
        s=sol.y[4].copy(),
        v_t=np.array([o.v_m[0] for o in outs]),
        F_total=np.array([o.F_total for o in outs]),
        tau=tau,
        tau_cmd=tau,
        a_hat=sol.y[5:13].T.copy(),
        path_length=path.length,
    )


def simulate_sampled(
    leg: LegModel,
    path: GaitPath,
    gains: FieldGains,
    q0: np.ndarray,
    duration: float,
    qd0: np.ndarray | None = None,
    mode: Mode = "adaptive",
    a_hat0: np.ndarray | None = None,
    exact_frame: bool = True,
    patient_torque: PatientTorque | None = None,
    rate_hz: float = 1000.0,
    substeps: int = 4,
    safety_limits: SafetyLimits | None = None,
) -> SimulationResult:
    """Sampled-data closed loop at ``rate_hz`` with zero-order-hold torque (sampled gain sets only): the
    true state → the law → the safety supervisor (``safety_limits``, default ``SafetyLimits()``; armed
    from the start, its arming ramp done) → the leg, as the control loop runs it but for the q̇
    estimator (the true q̇ is used). A latched fault holds zero torque to the end (``result.fault``
    says which; the path quantities are NaN from then on)."""
    if not (np.isfinite(rate_hz) and rate_hz > 0) or substeps < 1:
        raise InvalidParameter(f"rate_hz must be > 0 and substeps ≥ 1, got {rate_hz!r}, {substeps!r}")
    ctrl = AdaptiveFFC(
        path, l1=leg.l1, l2=leg.l2, gains=gains, mode=mode, a_hat0=a_hat0, true_theta=leg.theta,
        exact_frame=exact_frame,
    )  # fmt: skip
    T = 1.0 / rate_hz
    supervisor = LoopSupervisor(safety_limits if safety_limits is not None else SafetyLimits(), T, -ARM_RAMP_S)
    n = round(duration * rate_hz) + 1
    x = np.concatenate([np.asarray(q0, dtype=float), np.zeros(2) if qd0 is None else np.asarray(qd0, dtype=float)])
    rec = {k: np.zeros((n, w)) for k, w in (("q", 2), ("qd", 2), ("foot", 2), ("F", 2), ("tau", 2), ("cmd", 2),
                                            ("a", 8), ("d", 1), ("s", 1), ("v_t", 1))}  # fmt: skip
    settings = ctrl.begin_sample(T)  # nothing ramps in this run: the settings of every tick
    records = law_gains(settings.gains)
    switches, blend_from = settings.switches()
    phase = np.zeros(PHASE_STATE)
    phase[0] = start_phase(path, x[:2], None, x[2:])[0]  # the start: the foot's seed on the path, taken as it is
    limits = supervisor.limits
    L = limits.arrays
    W, Y, a_dot, event_in = np.empty((2, 8)), np.empty((2, 8)), np.empty(8), np.empty(EVENT_IN)
    joint, target = np.empty(2, np.int64), np.empty(2)
    a = tuple(float(v) for v in leg.theta)
    args = (x, a, float(leg.l1), float(leg.l2), int(substeps), path.l1, path.l2, ctrl.law_parameters(), ctrl.estimate,
            phase, path.spline_table, records.field, records.adaptation, switches, blend_from, T, supervisor.values,
            L.q_min, L.q_max, L.velocity, L.band_lo, L.band_hi, L.tau, L.rate, float(limits.watchdog_timeout(T)),
            ARM_RAMP_S, CORE_BITS, W, Y, a_dot, joint, target, event_in, rec["q"], rec["qd"], rec["foot"], rec["F"],
            rec["tau"], rec["cmd"], rec["a"], rec["d"][:, 0], rec["s"][:, 0], rec["v_t"][:, 0])  # fmt: skip
    k = 0
    while k < n:  # all ticks in one call, but for a tick where a fault rose (its events logged) or a patient torque
        k_to = n if patient_torque is None else k + 1
        k, risen = sampled_ticks(k, k_to, patient_torque is None, *args)
        if risen:
            supervisor.record(step_events(risen, (k - 1) * T, event_in, supervisor, T, joint, target))
        if patient_torque is not None:  # a Python function, held over each RK4 substep from its start
            t, tau, h = (k - 1) * T, rec["tau"][k - 1], T / substeps
            for j in range(substeps):
                total = tau + np.asarray(patient_torque(t + j * h, x[:2].copy(), x[2:].copy()), dtype=float)
                x[:] = rk4_period(a, leg.l1, x[0], x[1], x[2], x[3], total[0], total[1], h, 1)
    return SimulationResult(
        t=np.arange(n) * T, q=rec["q"], qd=rec["qd"], foot=rec["foot"], d=rec["d"][:, 0], s=rec["s"][:, 0],
        v_t=rec["v_t"][:, 0], F_total=rec["F"], tau=rec["tau"], tau_cmd=rec["cmd"], a_hat=rec["a"],
        path_length=path.length, fault=supervisor.cause,
    )  # fmt: skip
