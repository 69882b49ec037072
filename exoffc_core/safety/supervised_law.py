"""One tick's torque: the control law, gated by the safety supervisor (the step no setting bypasses).

The arithmetic is one compiled call (``supervised_step_kernel.supervised_step``: the law, the
supervisor's core on its command, â's step); this module prepares its inputs from the controller and
the supervisor and hands each its part of the result.
"""

from __future__ import annotations

import numpy as np

from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.law import ControlOutput, start_phase
from exoffc_core.control.law_kernel import FieldRecord, LawGains, LawResult, LawSwitches, law_gains
from exoffc_core.jit import entry_point
from exoffc_core.plant import PlantState
from exoffc_core.safety.supervise import ARM_RAMP_S, CORE_BITS, FaultEvent, Verdict, fault_events, leg_verdict
from exoffc_core.safety.supervised_step_kernel import supervised_step
from exoffc_core.safety.supervisor import LoopSupervisor

_IDLE = LawSwitches(False, False, False, False, True, 1.0, 1.0, 1.0, 0.01)
"""The switches passed on a tick whose law does not run."""
_ENTRY: list = []


def _arguments(q1: float, q2: float, w1: float, w2: float, m1: float, m2: float, law: bool, controller: AdaptiveFFC,
               s0: float, track: bool, gains: LawGains, switches: LawSwitches, blend_from: FieldRecord, period: float,
               t_safe: float, last_valid_t: float, supervisor: LoopSupervisor, device_stop: bool, device_fault: bool,
               *buffers: np.ndarray) -> tuple:  # fmt: skip
    # ``supervised_step``'s arguments, each of the one type its compiled entry takes.
    path, sup, limits = controller.path, supervisor.state, supervisor.limits
    L, last_tau = limits.arrays, sup.last_tau
    return (
        q1, q2, w1, w2, m1, m2, law, path.l1, path.l2, controller.law_parameters(), controller.estimate, s0, track,
        path.spline_table, gains.field, gains.adaptation, switches, blend_from, float(period), float(t_safe),
        float(last_valid_t), bool(sup.armed), float(sup.arm_time), int(sup.latched), float(last_tau[0]),
        float(last_tau[1]), supervisor.stop_requested, device_stop, device_fault, L.q_min, L.q_max, L.velocity,
        L.band_lo, L.band_hi, L.tau, L.rate, float(limits.watchdog_timeout(period)), supervisor.lost_after(),
        ARM_RAMP_S, CORE_BITS, *buffers,
    )  # fmt: skip


def compile_step(controller: AdaptiveFFC, supervisor: LoopSupervisor, period: float) -> None:
    """Compile the step (or load it from numba's cache) for the argument types every tick passes, before any
    tick: its entry is made for a tick whose law does not run; nothing is computed, nothing changes."""
    gains = law_gains(controller.gains)
    buffers = (np.empty((2, 8)), np.empty((2, 8)), np.empty(8), np.empty(2, np.int64), np.empty(2))
    _step(_arguments(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, controller, 0.0, False, gains, _IDLE, gains.field, period,
                     0.0, 0.0, supervisor, False, False, *buffers))  # fmt: skip


def _step(args: tuple):
    # ``supervised_step``'s compiled entry for the argument types this module passes (``jit.entry_point``:
    # the per-call type dispatch costs more than the step). Every argument is built here with its type fixed
    # (floats, bools, ints, float64 arrays, the law's records); tests/safety/test_supervised_law.py checks
    # that every kind of tick passes exactly this signature.
    if not _ENTRY:
        _ENTRY.append(entry_point(supervised_step, args))
    return _ENTRY[0]


def supervised_torque(controller: AdaptiveFFC, supervisor: LoopSupervisor, state: PlantState, qd: np.ndarray,
                      period: float, t_safe: float, last_valid_t: float,
                      run_law: bool) -> tuple[Verdict, ControlOutput | None]:  # fmt: skip
    """The supervisor's verdict on this tick's torque, and the law's output when the law ran
    (``supervised_step_of``, its result as a ``ControlOutput``)."""
    verdict, result = supervised_step_of(controller, supervisor, state, qd, period, t_safe, last_valid_t, run_law)
    return verdict, None if result is None else controller.last


def supervised_step_of(controller: AdaptiveFFC, supervisor: LoopSupervisor, state: PlantState, qd: np.ndarray,
                       period: float, t_safe: float, last_valid_t: float,
                       run_law: bool) -> tuple[Verdict, LawResult | None]:  # fmt: skip
    """The supervisor's verdict on this tick's torque, and the compiled law's result when the law ran.

    The law runs when ``run_law`` (the loop is not paused), the supervisor is armed and the state
    passes its judgement (finite, in range: ``supervised_step_kernel.admits_law``); the supervisor
    then checks its command before â's step (a tick whose torque a limit changed does not adapt).
    Otherwise the supervisor checks zero torque, so its watchdog and range checks run every tick,
    armed or not. The device's stop and fault bits count only while armed: disarmed they block Arm
    instead (``loop_commands.arm_block``), so a device that clears its latch on the host's
    enable-low frame is not latched again by its reply.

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
    q1, q2, w1, w2 = float(q[0]), float(q[1]), float(qd[0]), float(qd[1])
    armed = supervisor.armed
    device_stop, device_fault = armed and state.device_stop, armed and state.device_fault
    law = armed and run_law  # wanted; the compiled step judges the state before it runs the law (admits_law)
    path = controller.path
    if law:
        settings = controller.begin_sample(period)
        s0, track = start_phase(path, q, controller.s, qd)
        switches, blend_from = settings.switches()
        gains = law_gains(settings.gains)
    else:  # the law's inputs are not read (records of the same types: one compiled signature)
        s0, track = 0.0, False
        gains = law_gains(controller.gains)
        switches, blend_from = _IDLE, gains.field
    W, Y, a_dot = np.empty((2, 8)), np.empty((2, 8)), np.empty(8)
    joint, target = np.empty(2, np.int64), np.empty(2)
    m = state.tau_measured
    m1, m2 = float(m[0]), float(m[1])
    args = _arguments(q1, q2, w1, w2, m1, m2, law, controller, s0, track, gains, switches, blend_from, period, t_safe,
                      last_valid_t, supervisor, bool(device_stop), bool(device_fault), W, Y, a_dot, joint,
                      target)  # fmt: skip
    sup, limits = supervisor.state, supervisor.limits
    r, core, law = _step(args)(*args)
    tau_cmd = (r.tau_hip, r.tau_knee) if law else (0.0, 0.0)  # an array only for a fault's event
    verdict = supervisor.take(leg_verdict(q, qd, tau_cmd, t_safe, sup, limits, period, core, joint, target,
                                          tau_measured=m, lost_after=supervisor.lost_after()))  # fmt: skip
    if not law:
        return verdict, None
    controller.end_compiled_sample(r, Y, a_dot, adapted=bool(verdict.adapt_allowed))
    return verdict, r


def step_events(risen: int, t: float, event_in: np.ndarray, supervisor: LoopSupervisor, period: float,
                joint: np.ndarray, target: np.ndarray) -> tuple[FaultEvent, ...]:  # fmt: skip
    """The fault events of a tick whose faults ``risen`` rose (``supervise.fault_events``), from what a compiled
    loop left in ``event_in`` (``supervised_step_kernel.keep_event_inputs``), ``joint`` and ``target``."""
    e = event_in
    return fault_events(np.asarray(risen, dtype=np.int64), np.asarray(t, dtype=float), e[0:2].copy(), e[2:4].copy(),
                        e[4:6].copy(), supervisor.limits, period, e[6:8].copy(), joint.copy(), target.copy(),
                        np.asarray(e[8], dtype=float), tau_measured=e[9:11].copy(),
                        lost_after=supervisor.lost_after())  # fmt: skip
