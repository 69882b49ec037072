"""Compiled kernels of the batched loop: numba, one loop over legs.

- ``plant`` (``_plant_legs``): one control period of the plant in one pass over the legs, each leg
  ``sim.plant_kernels.leg_period`` (the patient's torque, then RK4 with ``joint_acceleration``): the
  plant's one implementation, which the single-leg ``SimulatedLeg`` calls too; ``rk4`` and
  ``patient`` are its two halves alone. There is no other plant: the numpy backend is the law's only.
- ``law`` (``_law_legs``): ``batch_law.control_law_batch`` with the projection of ``batch_path``
  (``frame`` on the first tick, else ``track``: Newton from the last phase), the field, the
  regressor and the adaptation rate. The numpy code of ``batch_law`` and ``batch_path`` is its
  reference: the same formulas in the same order of operations, so they differ by the last bits of
  sin/cos only (libm here, numpy's SIMD versions there); ``tests/batch/test_batch_kernels.py``
  holds them together.

Legs are independent (``prange``: the legs are shared between the cores; nothing mixes legs, so a
leg's numbers do not depend on N or on the number of threads). ``safety.supervise`` (its own compiled
loop over legs) and the loop's bookkeeping run once per tick on (N, 2) arrays.

Constants of other modules (Newton iterations, MIN_FOCUS, the knee guard's gains ...) are passed
as arguments, never read as globals: numba freezes globals into its on-disk cache, whose
invalidation only sees this file. For the same reason (the cached plant kernels compile in
``plant_kernels``' functions, of another file) ``check_cache`` compares them with those functions,
leg by leg, on their first use in a process and recompiles without the cache if they differ.

Each kernel exists serial and parallel (``prange``: legs shared between the cores); they give the
same numbers bit for bit, so which one runs is a matter of speed: for N ≥ ``PARALLEL_MIN_LEGS``
the faster as last measured (both are timed every ``PROBE_EVERY`` calls): on a machine shared
with other work a parallel region waits for its slowest thread and can cost more than the serial
loop. Environment: ``EXOFFC_BATCH_BACKEND`` = ``numba`` (default) or ``numpy`` (the law's numpy
reference); ``EXOFFC_BATCH_THREADS`` (threads, default one per core; a process pool that fills
the cores should set 1); ``EXOFFC_BATCH_PARALLEL`` = ``auto`` / ``always`` / ``never``;
``EXOFFC_BATCH_PARALLEL_MIN_LEGS``.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from typing import Any

import numba
import numpy as np
from numba import prange

from exoffc_core.jit import njit as _njit
from exoffc_core.sim.plant_kernels import leg_period, leg_row, patient_torque, rk4_period

AVAILABLE = True
"""numba is a dependency; ``EXOFFC_BATCH_BACKEND=numpy`` still runs the numpy reference of the law instead."""
PARALLEL_MIN_LEGS = int(os.environ.get("EXOFFC_BATCH_PARALLEL_MIN_LEGS", "1000"))
"""Below this many legs the serial kernels run (``EXOFFC_BATCH_PARALLEL_MIN_LEGS``): waking the threads costs
tens of µs per parallel region, and on a loaded machine a region waits for its slowest thread."""
# OpenMP workers that spin between regions (libgomp's default) take the cores from everything else on a
# shared machine, our own main thread included; they sleep at once with PASSIVE. The user's setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
_backend = os.environ.get("EXOFFC_BATCH_BACKEND", "numba" if AVAILABLE else "numpy")
if _backend not in ("numba", "numpy"):
    raise ValueError(f"EXOFFC_BATCH_BACKEND must be 'numba' or 'numpy', got {_backend!r}")
if _backend == "numba" and not AVAILABLE:
    warnings.warn("EXOFFC_BATCH_BACKEND=numba but numba does not import: the batched loop runs on numpy", stacklevel=1)
    _backend = "numpy"


def set_threads(n: int) -> None:
    """Threads of the parallel kernels (1: serial kernels only). A process pool that already fills the cores
    (a sweep's workers) should set 1: two busy threads per core only wait for each other."""
    if AVAILABLE:
        numba.set_num_threads(int(n))


def backend() -> str:
    """``"numba"`` or ``"numpy"``: what the batched loop's hot parts run on."""
    return _backend


def set_backend(name: str) -> str:
    """Switch the backend (``"numba"`` or ``"numpy"``); returns the previous one."""
    global _backend
    if name not in ("numba", "numpy"):
        raise ValueError(f"backend must be 'numba' or 'numpy', got {name!r}")
    if name == "numba" and not AVAILABLE:
        raise RuntimeError("numba is not installed: only the numpy backend is available")
    old, _backend = _backend, name
    return old


def use_kernels() -> bool:
    return _backend == "numba"


def describe() -> str:
    """One line: the kernel path in use (for benchmarks and logs)."""
    if _backend == "numpy":
        return "numpy reference of the law; the plant compiled (sim.plant_kernels)"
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


@_njit
def _wrap(s, length):
    # BatchPaths._wrap: σ mod L (Python's %) only where σ left [0, L).
    if s >= 0.0 and s < length:
        return s
    return s % length


@_njit
def _path_eval(coef, knots, seg_base, knot_base, n, h, length, s):
    # BatchPaths._eval for one leg: C, C', C'' at σ (wrapped).
    s = _wrap(s, length)
    i = 0 if math.isnan(s) else min(int(s / h), n - 1)  # NaN never reaches here; no out-of-bounds read if it did
    while i > 0 and s < knots[knot_base + i]:
        i -= 1
    while i < n - 1 and s >= knots[knot_base + i + 1]:
        i += 1
    u = s - knots[knot_base + i]
    r = seg_base + i
    a0, a1, a2, a3 = coef[r, 0], coef[r, 1], coef[r, 2], coef[r, 3]
    b0, b1, b2, b3 = coef[r, 4], coef[r, 5], coef[r, 6], coef[r, 7]
    x = ((a0 * u + a1) * u + a2) * u + a3
    y = ((b0 * u + b1) * u + b2) * u + b3
    dx = (3 * a0 * u + 2 * a1) * u + a2
    dy = (3 * b0 * u + 2 * b1) * u + b2
    return x, y, dx, dy, 6 * a0 * u + 2 * a1, 6 * b0 * u + 2 * b1


@_njit
def _project(coef, knots, seg_base, knot_base, n, h, length, fx, fy, s0, first, max_step, iterations, min_focus):
    # BatchPaths.frame (first tick) or BatchPaths.track, then frame: (σ, P_d, t̂, d, κ, |C'|).
    s = s0
    if not first:
        lo, hi = s0 - max_step, s0 + max_step
        for _ in range(iterations):
            x, y, dx, dy, ddx, ddy = _path_eval(coef, knots, seg_base, knot_base, n, h, length, s)
            ex, ey = fx - x, fy - y
            grad = ex * dx + ey * dy
            sp2 = dx * dx + dy * dy
            hess = max(sp2 - (ex * ddx + ey * ddy), min_focus * sp2)
            s_new = min(max(s + grad / hess, lo), hi)
            converged = abs(s_new - s) < 1e-12
            s = s_new
            if converged:
                break
    x, y, dx, dy, ddx, ddy = _path_eval(coef, knots, seg_base, knot_base, n, h, length, s)
    sp = np.hypot(dx, dy)
    tx, ty = dx / sp, dy / sp
    kappa = -(dx * ddy - dy * ddx) / sp**3.0
    d = ty * (fx - x) - tx * (fy - y)
    return _wrap(s, length), x, y, tx, ty, d, kappa, sp


@_njit
def _dot8(w, a):
    # (W * â).sum(axis=1) of batch_law: numpy's pairwise sum of the 8 products.
    return ((w[0] * a[0] + w[1] * a[1]) + (w[2] * a[2] + w[3] * a[3])) + (
        (w[4] * a[4] + w[5] * a[5]) + (w[6] * a[6] + w[7] * a[7])
    )


def _law_legs(q, qd, s_prev, a_hat, l1, l2, coef, knots, seg_base, knot_base, n_seg, seg_h, length,
              first, max_step, iterations, min_focus, exact_frame, gains, P, p_diag, lower, upper, box,
              guard, work, tau_out, a_dot_out, proj_out, v_out):  # fmt: skip
    # gains: c, D_t, K_ft, K_dt, K_n, n, K_dn, κ_cap, dead zone, error gate (NaN: none);
    # guard: sin(SINGULAR_ZERO), sin(SINGULAR_FULL), SINGULAR_FULL, KNEE_GUARD_STIFFNESS, KNEE_GUARD_DAMPING, 1°.
    c, D_t, K_ft, K_dt, K_n = gains[0], gains[1], gains[2], gains[3], gains[4]
    n_exp, K_dn, kappa_cap, dead_zone, error_gate = int(gains[5]), gains[6], gains[7], gains[8], gains[9]
    sin_lo, sin_hi, singular_full, k_guard, d_guard, one_deg = (
        guard[0],
        guard[1],
        guard[2],
        guard[3],
        guard[4],
        guard[5],
    )
    for i in prange(q.shape[0]):
        q1, q2, w1, w2 = q[i, 0], q[i, 1], qd[i, 0], qd[i, 1]
        L1, L2 = l1[i], l2[i]
        c1, s1 = np.cos(q1), np.sin(q1)
        q12 = q1 + q2
        c12, s12 = np.cos(q12), np.sin(q12)
        J00, J01 = L1 * c1 + L2 * c12, L2 * c12
        J10, J11 = -L1 * s1 - L2 * s12, -L2 * s12
        fx, fy = L1 * s1 + L2 * s12, L1 * c1 + L2 * c12
        xd0, xd1 = J00 * w1 + J01 * w2, J10 * w1 + J11 * w2
        s, px, py, tx, ty, d, kappa_raw, speed = _project(coef, knots, seg_base[i], knot_base[i], n_seg, seg_h[i],
                                                          length[i], fx, fy, s_prev[i], first, max_step, iterations,
                                                          min_focus)  # fmt: skip
        nx, ny = ty, -tx
        v_t = tx * xd0 + ty * xd1
        v_n = nx * xd0 + ny * xd1
        kappa = min(max(kappa_raw, -kappa_cap), kappa_cap)
        focus = max(1.0 - kappa * d, min_focus)
        omega = kappa * v_t / focus if exact_frame else 0.0

        f_t = K_ft - K_dt * v_t if abs(d) <= D_t else 0.0
        dn = d if n_exp == 1 else (d * d if n_exp == 2 else d ** float(n_exp))  # numpy's d**n
        f_n = -K_n * dn - K_dn * v_n
        r0, r1 = tx * f_t + nx * f_n, ty * f_t + ny * f_n
        tf0, tf1 = J00 * r0 + J10 * r1, J01 * r0 + J11 * r1

        cq2, sq2 = np.cos(q2), np.sin(q2)
        sq = abs(sq2)
        x = min(max((sq - sin_lo) / (sin_hi - sin_lo), 0.0), 1.0)
        beta = 1.0 if sq >= sin_hi else (0.0 if sq <= sin_lo else x * x * (3.0 - 2.0 * x))
        live = beta > 0.0
        det = J00 * J11 - J01 * J10 if live else 1.0

        w12 = w1 + w2
        Jd00, Jd01 = -L1 * s1 * w1 - L2 * s12 * w12, -L2 * s12 * w12
        Jd10, Jd11 = -L1 * c1 * w1 - L2 * c12 * w12, -L2 * c12 * w12
        b0, b1 = c * tx, c * ty
        r_1, r_2 = (J11 * b0 - J01 * b1) / det, (J00 * b1 - J10 * b0) / det
        b0 = omega * c * nx - (Jd00 * r_1 + Jd01 * r_2)
        b1 = omega * c * ny - (Jd10 * r_1 + Jd11 * r_2)
        u_1, u_2 = (J11 * b0 - J01 * b1) / det, (J00 * b1 - J10 * b0) / det
        r_1, r_2, u_1, u_2 = beta * r_1, beta * r_2, beta * u_1, beta * u_2

        cw1 = w2 * r_1 + w12 * r_2
        cw2 = -w1 * r_1
        m1, m2 = 2.0 * u_1 + u_2, u_1
        W0, W1, g = work[i, 0], work[i, 1], work[i, 2]
        W0[:] = 0.0
        W1[:] = 0.0
        W0[0] = L1 * (cq2 * m1 - sq2 * cw1)
        W1[0] = L1 * (cq2 * m2 - sq2 * cw2)
        W0[1] = L1 * (sq2 * m1 + cq2 * cw1)
        W1[1] = L1 * (sq2 * m2 + cq2 * cw2)
        W0[2] = u_2
        W1[2] = u_1 + u_2
        W0[3] = u_1
        W0[4] = -s12
        W1[4] = -s12
        W0[5] = c12
        W1[5] = c12
        W0[6] = c1
        W0[7] = -s1

        ai = a_hat[i]
        tau0 = _dot8(W0, ai) + tf0
        tau1 = _dot8(W1, ai) + tf1
        e = singular_full - q2
        if e > 0.0:
            tau1 = tau1 + (k_guard * e - d_guard * w2 * min(1.0, e / one_deg))
        else:
            tau1 = tau1 + 0.0  # as np.where(e > 0, guard, 0.0) adds (−0.0 becomes 0.0)
        tau_out[i, 0], tau_out[i, 1] = tau0, tau1

        p0, p1 = v_t - c, v_n - 0.0
        norm = np.hypot(p0, p1)
        learn = live and norm > dead_zone
        if not math.isnan(error_gate):  # NaN: no gate
            learn = learn and not (norm > error_gate)
        if learn:
            scale = 1.0 - dead_zone / norm if dead_zone > 0.0 else 1.0
            for j in range(8):
                Z0 = (J11 * W0[j] - J10 * W1[j]) / det
                Z1 = (J00 * W1[j] - J01 * W0[j]) / det
                g[j] = (tx * Z0 + ty * Z1) * p0 + (nx * Z0 + ny * Z1) * p1
            for j in range(8):
                if p_diag:
                    pg = g[j] * P[j, j]
                else:
                    pg = 0.0
                    for m in range(8):
                        pg += g[m] * P[j, m]
                rate = beta * (-pg * scale)
                if box and ((a_hat[i, j] <= lower[j] and rate < 0) or (a_hat[i, j] >= upper[j] and rate > 0)):
                    rate = 0.0
                a_dot_out[i, j] = rate
        else:
            for j in range(8):
                a_dot_out[i, j] = 0.0
        proj_out[0, i], proj_out[1, i], proj_out[2, i], proj_out[3, i] = s, px, py, tx
        proj_out[4, i], proj_out[5, i], proj_out[6, i], proj_out[7, i] = ty, d, kappa_raw, speed
        v_out[0, i], v_out[1, i] = v_t, v_n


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


_SOURCES = {"rk4": _rk4_legs, "law": _law_legs, "patient": _patient_legs, "plant": _plant_legs}


def _make(cache: bool) -> dict[tuple[str, bool], Any]:
    out = {}
    for name, fn in _SOURCES.items():
        out[name, True] = _njit(_renamed(fn, "_parallel"), parallel=True, cache=cache)
        out[name, False] = _njit(_renamed(fn, "_serial"), cache=cache)
    return out


_kernels: dict = _make(cache=True) if AVAILABLE else {}
if AVAILABLE and os.environ.get("EXOFFC_BATCH_THREADS"):
    numba.set_num_threads(int(os.environ["EXOFFC_BATCH_THREADS"]))
compile_seconds: dict[str, float] = {}
"""Wall time [s] of each kernel's first call in this process (JIT compile, or load from numba's cache)."""
_checked: set[str] = set()


def parallel_for(n: int) -> bool:
    """Whether N legs run on the parallel kernels (more than one numba thread and N ≥ ``PARALLEL_MIN_LEGS``)."""
    return n >= PARALLEL_MIN_LEGS and numba.get_num_threads() > 1


def _check_patients(rng, n: int):
    # Patients of every kind at once (walking, weak, spastic, trembling, damped) on a random gait table.
    from exoffc_core.sim.plant_kernels import PatientArrays

    def u(lo, hi, shape=n):
        return rng.uniform(lo, hi, shape)

    return PatientArrays(
        active=True, start_phase=u(0, 1), cycle_time=u(1, 3), breaks=np.linspace(0.0, 1.0, 5),
        table=rng.uniform(-1.0, 1.0, (1, 4, 9, 2)), which=np.zeros(n, np.int64), theta=np.empty((n, 8)),
        l1=np.empty(n), effort=u(0, 1), pd_stiffness=u(0, 10), pd_damping=u(0, 1), knee_strength=u(0, 1),
        hip_strength=u(0, 1), spasticity=u(0, 3, (n, 2)), spasticity_threshold=u(0, 1), tremor_amplitude=u(0, 1),
        tremor_frequency=u(1, 8), passive_damping=u(0, 1),
    )  # fmt: skip


def check_cache(names: tuple[str, ...] = ("rk4", "plant")) -> float:
    """The batched plant kernels (``names``) against ``plant_kernels``' own compiled functions, leg by leg, on a
    few random legs; recompiles every kernel without the cache (with a warning) if they differ at all: numba's
    cache of a kernel here does not see an edit of ``plant_kernels`` (another file), whose functions it has
    compiled in. Returns the largest difference. Run on a kernel's first use in a process."""
    global _kernels
    _checked.update(names)
    rng = np.random.default_rng(20261215)
    n = 3
    patients = _check_patients(rng, n)
    theta, l1 = patients.theta, patients.l1
    theta[:] = rng.uniform(0.05, 2.0, (n, 8))
    theta[:, 3] += 4.0 * theta[:, 2]  # a positive-definite mass matrix
    l1[:] = rng.uniform(0.3, 0.5, n)
    q, qd, tau = rng.uniform(0.0, 3.0, (n, 2)), rng.uniform(-3.0, 3.0, (n, 2)), rng.uniform(-50.0, 50.0, (n, 2))
    for a in (theta, l1, tau):
        a.setflags(write=False)  # as LegBatch's and the supervisor's: the compiled signature of the loop
    want: dict[str, tuple[np.ndarray, np.ndarray]] = {"rk4": (np.empty((n, 2)), np.empty((n, 2))),
                                                      "plant": (np.empty((n, 2)), np.empty((n, 2)))}  # fmt: skip
    tau_p = np.empty((n, 2))
    for i in range(n):
        y = rk4_period(leg_row(theta, i), l1[i], q[i, 0], q[i, 1], qd[i, 0], qd[i, 1], tau[i, 0], tau[i, 1], 1e-3, 4)
        want["rk4"][0][i], want["rk4"][1][i] = y[:2], y[2:]
        leg_period(i, 0.37, q, qd, tau, 1e-3, 4, patients, tau_p, *want["plant"])
    worst = 0.0
    for parallel in (False, True):
        for name in names:
            got = np.empty((n, 2)), np.empty((n, 2))
            t0 = time.perf_counter()
            if name == "rk4":
                _kernels[name, parallel](theta, l1, q, qd, tau, 1e-3, 4, *got)
            else:
                _kernels[name, parallel](0.37, q, qd, tau, 1e-3, 4, patients, np.empty((n, 2)), *got)
            compile_seconds.setdefault(f"{name}_{'parallel' if parallel else 'serial'}", time.perf_counter() - t0)
            worst = max(worst, *(float(np.max(np.abs(g - w))) for g, w in zip(got, want[name])))
    if worst != 0.0:
        warnings.warn(f"numba's cached batch plant differs from plant_kernels by {worst:.3g}: a stale cache "
                      "(plant_kernels changed?); recompiling without the cache. Delete "
                      "exoffc_core/batch/__pycache__/kernels.*.nbi/.nbc to refresh it.", stacklevel=2)  # fmt: skip
        _kernels = _make(cache=False)
    return worst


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
    if name not in _checked and name in ("rk4", "plant"):
        check_cache((name,))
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


_ZEROS8 = np.zeros(8)


def law(q, qd, s_prev, a_hat, l1, l2, tables, first, max_step, iterations, min_focus, exact_frame, gains, P, p_diag,
        lower, upper, guard):  # fmt: skip
    """``batch_law.control_law_batch`` compiled. ``tables``: (coef, knots, seg_base, knot_base, n_seg, h, L) of
    ``BatchPaths``; ``gains``, ``guard``: the float vectors ``_law_legs`` reads. Returns (τ (N, 2), â̇ (N, 8),
    projection rows (8, N): σ, P_d x, P_d y, t̂ x, t̂ y, d, κ, |C'|, (v_t, v_n) rows (2, N))."""
    n = q.shape[0]
    coef, knots, seg_base, knot_base, n_seg, seg_h, length = tables
    box = lower is not None and upper is not None
    lo, hi = (lower, upper) if box else (_ZEROS8, _ZEROS8)
    tau, a_dot, proj, v = np.empty((n, 2)), np.empty((n, 8)), np.empty((8, n)), np.empty((2, n))
    work = np.empty((n, 3, 8))
    _call("law", n, as_float64(q), as_float64(qd), as_float64(s_prev), as_float64(a_hat), as_float64(l1),
          as_float64(l2), coef, knots, seg_base, knot_base, int(n_seg), seg_h, length, bool(first), float(max_step),
          int(iterations), float(min_focus), bool(exact_frame), gains, P, bool(p_diag), lo, hi, box, guard, work, tau,
          a_dot, proj, v)  # fmt: skip
    return tau, a_dot, proj, v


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
