"""Compiled kernels of the batched loop: numba, one loop over legs, each leg the single-leg functions.

- ``plant`` (``_plant_legs``): one control period of the plant, each leg ``sim.plant_kernels.leg_period``
  (the patient's torque, then RK4 with ``joint_acceleration``): the plant's one implementation, which
  the single-leg ``SimulatedLeg`` calls too; ``rk4`` and ``patient`` are its two halves alone.
- ``rate`` (``_rate_legs``): the q̇ estimator's step, each leg ``control.velocity_kernel.estimate_rate``.
- ``step`` (``_step_legs``): ``safety.supervised_step_kernel.supervised_step`` for each leg (the law, the
  supervisor's core on its command, â's step): the one implementation the single-leg loops call too.

Legs are independent (``prange``: the legs are shared between the cores; nothing mixes legs, so a
leg's numbers do not depend on N or on the number of threads). The loop's bookkeeping runs once per tick
on (N, 2) arrays. The functions called
here are inlined from other files: ``exoffc_core.jit`` stamps every cached kernel with all of the
project's compiled sources, so an edit of any of them recompiles these.

Each kernel exists serial and parallel (``prange``: legs shared between the cores); they give the
same numbers bit for bit, so which one runs is a matter of speed: for N ≥ ``PARALLEL_MIN_LEGS``
the faster as last measured (both are timed every ``PROBE_EVERY`` calls): on a machine shared
with other work a parallel region waits for its slowest thread and can cost more than the serial
loop. Environment: ``EXOFFC_BATCH_THREADS`` (threads, default one per core; a process pool that
fills the cores should set 1); ``EXOFFC_BATCH_PARALLEL`` = ``auto`` / ``always`` / ``never``;
``EXOFFC_BATCH_PARALLEL_MIN_LEGS``.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numba
import numpy as np
from numba import prange

from exoffc_core.control.law_kernel import LawSwitches
from exoffc_core.control.velocity_kernel import estimate_rate
from exoffc_core.jit import njit as _njit
from exoffc_core.safety.supervised_step_kernel import supervised_step
from exoffc_core.sim.plant_kernels import leg_period, leg_row, patient_torque, rk4_period

PARALLEL_MIN_LEGS = int(os.environ.get("EXOFFC_BATCH_PARALLEL_MIN_LEGS", "1000"))
"""Below this many legs the serial kernels run (``EXOFFC_BATCH_PARALLEL_MIN_LEGS``): waking the threads costs
tens of µs per parallel region, and on a loaded machine a region waits for its slowest thread."""
# OpenMP workers that spin between regions (libgomp's default) take the cores from everything else on a
# shared machine, our own main thread included; they sleep at once with PASSIVE. The user's setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def set_threads(n: int) -> None:
    """Threads of the parallel kernels (1: serial kernels only). A process pool that already fills the cores
    (a sweep's workers) should set 1: two busy threads per core only wait for each other."""
    numba.set_num_threads(int(n))


def describe() -> str:
    """One line: the kernel path in use (for benchmarks and logs)."""
    layer: str
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel kernel has run yet
        layer = "not started"
    if timing:
        measured = "; measured ns/leg (serial/parallel): " + ", ".join(
            f"{k} {v.get('serial', math.nan):.0f}/{v.get('parallel', math.nan):.0f}" for k, v in sorted(timing.items())
        )
    else:
        measured = ""
    return (f"numba {numba.__version__} kernels (plant: patient + RK4; projection + law + regressor), parallel "
            f"over legs on {numba.get_num_threads()} threads (threading layer: {layer}) from N ≥ {PARALLEL_MIN_LEGS} "
            f"({PARALLEL}: when measured faster than serial, probed every {PROBE_EVERY} calls), serial below; "
            f"fastmath off; "
            f"cache: {_kernels['rk4', False].stats.cache_path}{measured}")  # fmt: skip


# --------------------------------------------------------------------------------------------- kernels
# Plain Python functions first (readable, and ``py_func`` of the compiled ones): compiled below.


def _rk4_legs(theta, l1, q, qd, tau, period, substeps, q_out, qd_out):
    for i in prange(q.shape[0]):
        y = rk4_period(leg_row(theta, i), l1[i], q[i, 0], q[i, 1], qd[i, 0], qd[i, 1], tau[i, 0], tau[i, 1], period,
                       substeps)  # fmt: skip
        q_out[i, 0], q_out[i, 1], qd_out[i, 0], qd_out[i, 1] = y


def _step_legs(q, qd, ok, s, a_hat, l1, l2, coef, knots, seg_base, knot_base, n_seg, seg_h, length, track, field,
               adaptation, switches, field_scale, dt, t, armed, arm_time, latched, last_tau, q_min, q_max, velocity,
               band_lo, band_hi, tau_limit, rate, timeout, ramp_s, bits, W, Y, a_dot, joint, target, tau_out,
               faults_out, latched_out, saturated_out, adapt_out, ramp_out, armed_out, age_out, d_out,
               cmd_out):  # fmt: skip
    # ``supervised_step_kernel.supervised_step`` for each leg, on its rows of the stacked path table (no gain
    # ramp: no blend; no STOP or device): the law where ``ok``, the supervisor, â's step in place; σ moves where
    # the law ran. Each leg's field level is its ``field_scale``; the other switches are the batch's.
    sw = switches
    for i in prange(q.shape[0]):
        table = (coef, knots, seg_base[i], knot_base[i], n_seg, seg_h[i], length[i])
        leg = LawSwitches(sw.field_on, sw.compensate, sw.learning, sw.forgetting, sw.exact_frame, field_scale[i],
                          sw.compensation_scale, sw.blend, sw.max_phase_step)  # fmt: skip
        # The leg's measured torque is what its plant holds: the torque sent last tick.
        r, v, ran = supervised_step(q[i, 0], q[i, 1], qd[i, 0], qd[i, 1], last_tau[i, 0], last_tau[i, 1], ok[i], l1[i],
                                    l2[i], a_hat[i], a_hat[i], s[i], track, table, field, adaptation, leg, field,
                                    dt, t, t, armed[i], arm_time[i], latched[i], last_tau[i, 0], last_tau[i, 1], False,
                                    False, False, q_min, q_max, velocity, band_lo, band_hi, tau_limit, rate, timeout,
                                    timeout, ramp_s, bits, W[i], Y[i], a_dot[i], joint[i], target[i])  # fmt: skip
        tau_out[i, 0], tau_out[i, 1], faults_out[i], latched_out[i] = v[0], v[1], v[2], v[3]
        saturated_out[i], adapt_out[i], ramp_out[i], armed_out[i], age_out[i] = v[4], v[5], v[6], v[7], v[8]
        ok[i] = ran  # the law ran: the state passed its judgement too
        if ran:
            s[i] = r.s
            cmd_out[i, 0], cmd_out[i, 1] = r.tau_hip, r.tau_knee
        else:
            cmd_out[i, 0] = cmd_out[i, 1] = 0.0
        d_out[i] = r.d


def _rate_legs(state, q, period, alpha, out):
    # ``velocity_kernel.estimate_rate`` for each leg (its row of the (N, RATE_STATE) state, in place).
    for i in prange(q.shape[0]):
        out[i, 0], out[i, 1] = estimate_rate(state[i], q[i, 0], q[i, 1], period, alpha)


def _patient_legs(t, q, qd, patients, out):
    for i in prange(q.shape[0]):
        out[i, 0], out[i, 1] = patient_torque(i, t, q[i, 0], q[i, 1], qd[i, 0], qd[i, 1], patients)


def _plant_legs(t, q, qd, tau, period, substeps, patients, tau_p, q_out, qd_out):
    # One control period of the plant in one pass over the legs (``plant_kernels.leg_period``: the patient's
    # torque at the period's start, held, then RK4 under τ + τ_p, as ``SimulatedLeg.apply``).
    for i in prange(q.shape[0]):
        leg_period(i, t, q, qd, tau, period, substeps, patients, tau_p, q_out, qd_out)


# ------------------------------------------------------------------------------------- compilation


def _renamed(fn, suffix: str):
    # The same code under another name: numba keys its cache by qualified name and bytecode, not by
    # ``parallel``, so the serial and the parallel kernel of one function need different names.
    import types

    code = fn.__code__.replace(co_name=fn.__name__ + suffix, co_qualname=fn.__qualname__ + suffix)
    return types.FunctionType(code, fn.__globals__, code.co_name, fn.__defaults__, fn.__closure__)


_SOURCES = {"rk4": _rk4_legs, "step": _step_legs, "patient": _patient_legs, "plant": _plant_legs, "rate": _rate_legs}


def _make(cache: bool) -> dict[tuple[str, bool], Any]:
    out = {}
    for name, fn in _SOURCES.items():
        out[name, True] = _njit(_renamed(fn, "_parallel"), parallel=True, cache=cache)
        out[name, False] = _njit(_renamed(fn, "_serial"), cache=cache)
    return out


_kernels: dict = _make(cache=True)
if os.environ.get("EXOFFC_BATCH_THREADS"):
    numba.set_num_threads(int(os.environ["EXOFFC_BATCH_THREADS"]))
compile_seconds: dict[str, float] = {}
"""Wall time [s] of each kernel's first call in this process (JIT compile, or load from numba's cache)."""


def parallel_for(n: int) -> bool:
    """Whether N legs run on the parallel kernels (more than one numba thread and N ≥ ``PARALLEL_MIN_LEGS``)."""
    return n >= PARALLEL_MIN_LEGS and numba.get_num_threads() > 1


PARALLEL = os.environ.get("EXOFFC_BATCH_PARALLEL", "auto")
"""For N ≥ ``PARALLEL_MIN_LEGS``: ``"auto"`` (the faster as measured), ``"always"`` or ``"never"``."""
if PARALLEL not in ("auto", "always", "never"):
    raise ValueError(f"EXOFFC_BATCH_PARALLEL must be auto, always or never, got {PARALLEL!r}")
PROBE_EVERY = 64
"""Of every this-many calls of a kernel on N ≥ ``PARALLEL_MIN_LEGS`` legs, one runs serial and one parallel, timed."""
timing: dict[str, dict[str, float]] = {}
"""Per kernel: the last measured cost [ns per leg] of its serial and parallel versions (moving average)."""
_calls: dict[str, int] = {}


def _call(name: str, n: int, *args) -> None:
    # Serial and parallel kernels give the same numbers bit for bit, so which one runs a call is a
    # matter of speed only: the faster of the two as last measured, both measured now and then (on a
    # shared machine a parallel region waits for its slowest thread, and can cost several times the
    # serial loop; on free cores it costs about half).
    if not parallel_for(n):
        parallel = False
    elif PARALLEL != "auto":
        parallel = PARALLEL == "always"
    else:
        c = _calls[name] = _calls.get(name, -1) + 1
        seen = timing.setdefault(name, {})
        if c < 4 or c % PROBE_EVERY < 2:  # probes: serial on even calls, parallel on odd ones
            parallel = c % 2 == 1
        else:
            parallel = seen.get("parallel", 0.0) <= seen.get("serial", math.inf)
    kernel = _kernels[name, parallel]
    key = f"{name}_{'parallel' if parallel else 'serial'}"
    t0 = time.perf_counter()
    kernel(*args)
    dt = time.perf_counter() - t0
    if key not in compile_seconds:
        compile_seconds[key] = dt
    elif n >= PARALLEL_MIN_LEGS:
        mode = "parallel" if parallel else "serial"
        seen = timing.setdefault(name, {})
        per_leg = dt / n * 1e9
        seen[mode] = per_leg if mode not in seen else 0.7 * seen[mode] + 0.3 * per_leg


def rk4(theta, l1, q, qd, tau, period, substeps):
    """``batch_plant.rk4_steps`` compiled: (q, q̇) after one period, shapes (N, 2)."""
    n = q.shape[0]
    q_out, qd_out = np.empty((n, 2)), np.empty((n, 2))
    _call(
        "rk4",
        n,
        as_float64(theta),
        as_float64(l1),
        as_float64(q),
        as_float64(qd),
        as_float64(tau),
        float(period),
        int(substeps),
        q_out,
        qd_out,
    )
    return q_out, qd_out


def as_float64(x: object) -> np.ndarray:
    # C-contiguous float64 (the kernels' one array type); a no-op for the loop's own arrays.
    if type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous:
        return x
    return np.ascontiguousarray(x, dtype=np.float64)


def step(q, qd, ok, s, a_hat, l1, l2, tables, track, gains, switches, field_scale, dt, t, sup, limits, timeout, ramp_s,
         bits):  # fmt: skip
    """``supervised_step_kernel.supervised_step`` for N legs. ``ok``: the legs whose law runs (N,) bool; ``s``
    (N,) and ``a_hat`` (N, 8) are updated in place; ``tables``: ``BatchPaths.kernel_tables``; ``track``: Newton
    from ``s`` (False: the frame at it, the first tick); ``gains``, ``switches``: the law's records, with each
    leg's field level from ``field_scale`` (N,); ``sup``: the supervisor's state (armed, arm time, latched, last
    τ as arrays); ``limits``: ``SafetyLimits``' arrays.

    Returns the supervisor's core outputs as flat arrays (τ (N, 2), faults, latched, saturated, adapt, ramp,
    armed, per-joint bits (N, 2), τ before the rate limit (N, 2), age), d (N,) (NaN where the law did not run)
    and the law's command τ_cmd (N, 2) (0 there).
    """
    n = q.shape[0]
    coef, knots, seg_base, knot_base, n_seg, seg_h, length = tables
    W, Y, a_dot = np.empty((n, 2, 8)), np.empty((n, 2, 8)), np.empty((n, 8))
    joint, target, tau = np.empty((n, 2), np.int64), np.empty((n, 2)), np.empty((n, 2))
    faults, latched = np.empty(n, np.int64), np.empty(n, np.int64)
    saturated, adapt, armed = np.empty(n, bool), np.empty(n, bool), np.empty(n, bool)
    ramp, age, d, cmd = np.empty(n), np.empty(n), np.empty(n), np.empty((n, 2))
    armed_in, arm_time, latched_in, last_tau = sup
    L = limits
    _call("step", n, as_float64(q), as_float64(qd), ok, s, a_hat, as_float64(l1), as_float64(l2), coef, knots,
          seg_base, knot_base, int(n_seg), seg_h, length, bool(track), gains.field, gains.adaptation, switches,
          as_float64(field_scale), float(dt), float(t), armed_in, arm_time, latched_in, last_tau, L.q_min, L.q_max,
          L.velocity, L.band_lo, L.band_hi, L.tau, L.rate, float(timeout), float(ramp_s), bits, W, Y, a_dot, joint,
          target, tau, faults, latched, saturated, adapt, ramp, armed, age, d, cmd)  # fmt: skip
    return (tau, faults, latched, saturated, adapt, ramp, armed, joint, target, age), d, cmd


def rate(state, q, period, alpha):
    """The q̇ estimates [rad/s] of N legs (``velocity_kernel.estimate_rate`` per leg, ``state`` (N, RATE_STATE) in
    place), shape (N, 2)."""
    n = q.shape[0]
    out = np.empty((n, 2))
    _call("rate", n, state, as_float64(q), float(period), float(alpha), out)
    return out


def patient(t, q, qd, patients):
    """The patients' torques [N·m] of N legs (``plant_kernels.patient_torque`` per leg), shape (N, 2)."""
    n = q.shape[0]
    out = np.empty((n, 2))
    _call("patient", n, float(t), as_float64(q), as_float64(qd), patients, out)
    return out


def plant(t, q, qd, tau, period, substeps, patients):
    """One period of the plant of N legs (``plant_kernels.leg_period`` per leg): (q, q̇, τ_patient), shapes (N, 2).
    ``patients``: the legs' ``PatientArrays`` (θ and l1 among them)."""
    n = q.shape[0]
    tau_p, q_out, qd_out = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    _call("plant", n, float(t), as_float64(q), as_float64(qd), as_float64(tau), float(period), int(substeps),
          patients, tau_p, q_out, qd_out)  # fmt: skip
    return q_out, qd_out, tau_p
