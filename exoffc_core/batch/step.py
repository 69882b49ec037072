"""The supervised law step for N legs: ``safety.supervised_step_kernel.supervised_step`` for each leg, in one
compiled loop (``batch.kernels``; the law Eq. 19–36 of docs/formulation.md, the safety supervisor, â's step).

It covers what the simulated leg's loop runs by default: mode "adaptive", compensation level 1, a field level per
leg (1 unless progressive assistance moves it), no gain ramp in progress, no STOP or device bits. A leg gets the
single-leg loop's numbers exactly: the same compiled function computes both.
"""

from __future__ import annotations

import numpy as np

from exoffc_core.batch import kernels as batch_kernels
from exoffc_core.batch.path import BatchPaths
from exoffc_core.control.gains import FieldGains
from exoffc_core.control.law import ControlSettings, adaptation_held
from exoffc_core.control.law_kernel import law_gains
from exoffc_core.errors import InvalidParameter
from exoffc_core.safety.supervise import ARM_RAMP_S, CORE_BITS, SafetyLimits, SupervisorState, Verdict, verdict_of


def supervised_step_batch(
    q: np.ndarray,
    qd: np.ndarray,
    ok: np.ndarray,
    s: np.ndarray,
    a_hat: np.ndarray,
    l1: np.ndarray,
    l2: np.ndarray,
    paths: BatchPaths,
    gains: FieldGains,
    first: bool,
    t: float,
    state: SupervisorState,
    limits: SafetyLimits,
    period: float,
    max_phase_step: float = 0.01,
    exact_frame: bool = True,
    field_scale: np.ndarray | None = None,
) -> tuple[Verdict, np.ndarray]:
    """One tick of N legs between the sensors and the actuators (``safety.supervised_law`` for each leg).

    Args:
        q, qd: Joint angles [rad] and rates [rad/s] as measured, shape (N, 2).
        ok: Legs whose law may run (armed, nothing latched), shape (N,) bool; on return, the legs whose law ran
            (their state passed the judgement of ``supervised_step_kernel.admits_law`` too).
        s: Phase σ [m] of each leg, shape (N,), moved in place where the law ran; on the ``first`` tick the
            phase of the global projection itself (no Newton step is taken from it).
        a_hat: Estimates â, shape (N, 8), stepped in place where adaptation is allowed.
        l1, l2: Thigh and shank lengths [m], shape (N,).
        paths: The legs' paths.
        gains: The gain set of every leg.
        first: True on the first tick of a run.
        t: The supervisor's clock [s] (loop time: the state is fresh every tick).
        state: The supervisor's state of every leg (arrays of shape (N,)).
        limits: The safety limits of every leg.
        period: Tick period T [s].
        field_scale: Each leg's field level in [0, 1], shape (N,) (None: 1 for every leg; progressive assistance
            sets it). No level may hold adaptation (``control.law.adaptation_held``): the batch adapts every leg.

    Returns:
        The supervisor's verdict for the N legs, and d [m] (N,) (NaN where the law did not run).
    """
    # The single-leg settings' own rule (mode "adaptive", levels 1, no ramp): the same switches, not a copy.
    switches, _ = ControlSettings(
        paths.paths[0], gains, exact_frame=exact_frame, max_phase_step=max_phase_step
    ).switches()
    if field_scale is None:
        field_scale = np.ones(len(s))
    else:
        held = adaptation_held(gains, float(np.min(field_scale)), 1.0)
        if held is not None:
            raise InvalidParameter(f"a leg's field level would hold its adaptation ({held}): not in the batched loop")
    c = np.ascontiguousarray
    sup = (c(state.armed, dtype=bool), c(state.arm_time, dtype=float), c(state.latched, dtype=np.int64),
           c(state.last_tau, dtype=float))  # fmt: skip
    ran = c(ok, dtype=bool).copy()
    core, d, tau_cmd = batch_kernels.step(q, qd, ran, s, a_hat, l1, l2, paths.kernel_tables, not first,
                                          law_gains(gains), switches, field_scale, period, t, sup, limits.arrays,
                                          limits.watchdog_timeout(period), ARM_RAMP_S, CORE_BITS)  # fmt: skip
    tau, faults, latched, saturated, adapt, ramp, armed, joint, target, age = core
    ok[...] = ran
    return verdict_of(
        q,
        qd,
        tau_cmd,
        t,
        state,
        limits,
        period,
        tau,
        faults,
        latched,
        saturated,
        adapt,
        ramp,
        armed,
        joint,
        target,
        age,
    ), d
