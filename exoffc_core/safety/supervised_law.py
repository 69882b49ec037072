"""One tick's torque: the control law, gated by the safety supervisor (the step no setting bypasses)."""

from __future__ import annotations

import numpy as np

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.law import ControlOutput
from exoffc_core.plant import PlantState
from exoffc_core.safety.supervise import Verdict
from exoffc_core.safety.supervisor import LoopSupervisor


def supervised_torque(controller: AdaptiveFFC, supervisor: LoopSupervisor, state: PlantState, qd: np.ndarray,
                      period: float, t_safe: float, last_valid_t: float,
                      run_law: bool) -> tuple[Verdict, ControlOutput | None]:  # fmt: skip
    """The supervisor's verdict on this tick's torque, and the law's output when the law ran.

    The law runs when ``run_law`` (the loop is not paused), the supervisor is armed and the state
    is finite; the supervisor then checks its command before the adaptation integrates (``gate``:
    a refused tick does not adapt). Otherwise the supervisor checks zero torque, so its watchdog
    and range checks run every tick, armed or not. The device's stop and fault bits count only
    while armed: disarmed they block Arm instead (``loop_commands.arm_block``), so a device that
    clears its latch on the host's enable-low frame is not latched again by its reply.

    Args:
        controller: The law (it keeps its output in ``controller.last``).
        supervisor: The one safety supervisor.
        state: This tick's sensor reading.
        qd: This tick's joint velocity [rad/s].
        period: Tick period [s].
        t_safe: The supervisor's clock [s].
        last_valid_t: When the last valid state came, on that clock [s] (NaN: none yet).
        run_law: False to hold the law (paused).
    """
    q = state.q
    armed = supervisor.armed
    device_stop, device_fault = armed and state.device_stop, armed and state.device_fault
    verdict: Verdict | None = None
    if armed and run_law and bool(np.all(np.isfinite(q))) and bool(np.all(np.isfinite(qd))):

        def gate(tau_cmd: np.ndarray) -> tuple[np.ndarray, bool]:
            nonlocal verdict
            verdict = supervisor.check(q, qd, tau_cmd, t_safe, last_valid_t, device_stop, device_fault)
            return verdict.tau, bool(verdict.adapt_allowed)

        controller.step(q, qd, period, gate=gate)
        if verdict is not None:
            return verdict, controller.last
    return supervisor.check(q, qd, np.zeros(2), t_safe, last_valid_t, device_stop, device_fault), None
