"""The compiled kernels of the batched loop (``batch_kernels``) on random states.

- The plant: each leg of the batched kernels is ``plant_kernels``' single-leg function, bit for bit
  (the plant's one implementation); the patient's torque also against an evaluation written here
  with scipy's splines (``DesiredGait.pose``) and ``leg_model.inverse_dynamics``.
- The supervised law step: each leg of the batched step is the single-leg ``supervised_torque`` (its own
  controller and supervisor), bit for bit (the one implementation, ``supervised_step_kernel``; the law is
  checked against independent derivations in tests/control/test_law.py, the supervisor in tests/safety).
- Serial and parallel kernels bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("numba")

from exoffc_core.batch import kernels as batch_kernels
from exoffc_core.batch.loop import LegBatch, run_batch
from exoffc_core.batch.plant import plant_period, rk4_steps
from exoffc_core.batch.step import supervised_step_batch
from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.control.gains import AdaptationGains, FieldGains
from exoffc_core.control.law import start_phase
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.model.leg_model import LegModel, inverse_dynamics, parameter_vector
from exoffc_core.plant import PlantState
from exoffc_core.safety.supervise import ARM_RAMP_S, Fault, SafetyLimits, SupervisorState
from exoffc_core.safety.supervised_law import supervised_torque
from exoffc_core.safety.supervisor import LoopSupervisor
from exoffc_core.sim import plant_kernels
from exoffc_core.sim.patient import DesiredGait, PatientModel
from exoffc_core.sim.plant_kernels import joint_acceleration, leg_row, rk4_period

N = 301
"""Random legs per check (not a multiple of anything: the parallel chunks end mid-way)."""


@pytest.fixture(params=["serial", "parallel"])
def mode(request, monkeypatch):
    monkeypatch.setattr(batch_kernels, "PARALLEL_MIN_LEGS", 1)
    monkeypatch.setattr(batch_kernels, "PARALLEL", "never" if request.param == "serial" else "always")
    return request.param


def random_plant(rng: np.random.Generator, n: int = N):
    legs = []
    for _ in range(n):  # de Leva bodies with exoskeleton links: physical θ (mass matrix positive definite)
        body = Anthropometry(body_mass=float(rng.uniform(45.0, 120.0)), height=float(rng.uniform(1.5, 2.0)),
                             sex=str(rng.choice(["female", "male"])), exo_thigh_mass=float(rng.uniform(0.0, 3.0)),
                             exo_shank_mass=float(rng.uniform(0.0, 2.0)))  # fmt: skip
        legs.append(PatientModel(anthropometry=body).leg_params())
    theta = np.array([parameter_vector(lp) for lp in legs])
    l1 = np.array([lp.thigh_length for lp in legs])
    q = np.column_stack([rng.uniform(1.5, 4.5, n), rng.uniform(-0.2, 2.0, n)])
    qd = rng.uniform(-6.0, 6.0, (n, 2))
    tau = rng.uniform(-100.0, 100.0, (n, 2))
    return theta, l1, q, qd, tau


def test_compiled_acceleration_is_the_formula_on_arrays():
    rng = np.random.default_rng(1)
    theta, l1, q, qd, tau = random_plant(rng)
    a_cols = tuple(theta[:, j] for j in range(8))
    want = joint_acceleration(a_cols, l1, q[:, 0], q[:, 1], qd[:, 0], qd[:, 1], tau[:, 0], tau[:, 1], xp=np)
    for i in range(N):
        args = (tuple(theta[i]), l1[i], q[i, 0], q[i, 1], qd[i, 0], qd[i, 1], tau[i, 0], tau[i, 1])
        got = plant_kernels._accel(*args)
        scalar = joint_acceleration(*args)  # xp=math: the single-leg plant
        for j in range(2):
            assert got[j] == scalar[j]
            assert abs(got[j] - want[j][i]) <= 1e-13 * max(1.0, abs(want[j][i]))


@pytest.mark.parametrize("substeps", [1, 4])
def test_rk4_kernel_is_the_single_leg_rk4_leg_by_leg(mode, substeps):
    rng = np.random.default_rng(2)
    theta, l1, q, qd, tau = random_plant(rng)
    for _ in range(3):
        got = rk4_steps(theta, l1, q, qd, tau, 1e-3, substeps)
        want = np.array(
            [rk4_period(leg_row(theta, i), l1[i], *q[i], *qd[i], *tau[i], 1e-3, substeps) for i in range(N)]
        )
        np.testing.assert_array_equal(got[0], want[:, :2])
        np.testing.assert_array_equal(got[1], want[:, 2:])
        q, qd = got


@pytest.fixture(scope="module")
def two_paths():
    """Two legs of different lengths: two paths, legs interleaved."""
    tall = PatientModel(anthropometry=Anthropometry(body_mass=80.0, height=1.90, sex="male"))
    return LegBatch((PatientModel(), tall)).paths


def gain_variants():
    full_p = np.diag(np.linspace(0.5, 2.0, 8))
    full_p[0, 1] = full_p[1, 0] = 0.1
    full_p[4, 6] = full_p[6, 4] = -0.2
    other = AdaptationGains(gain=tuple(map(tuple, full_p)), error_gate=1.5)  # no box, no dead zone, full P
    return {
        "default": FieldGains(),
        "gate_full_P_cubic": FieldGains().replace(adaptation=other, normal_exponent=3, normal_scale=0.01),
    }


@pytest.mark.parametrize("gains", list(gain_variants()), ids=str)
def test_the_batched_step_is_the_single_leg_step_leg_by_leg(mode, two_paths, gains):
    """Two ticks: the first from each leg's global projection (no Newton step), the second tracking from the
    phase it found; knees across the singularity fade and the guard; â on the box; low limits, so that the
    supervisor limits the torque of some legs (and holds their adaptation); a few legs disarmed or latched.
    Each leg of the batch against its own single-leg controller and supervisor (``supervised_torque``)."""
    rng = np.random.default_rng(3)
    paths = two_paths.select(np.arange(N) % 2)
    g = gain_variants()[gains]
    l1 = np.array([p.l1 for p in paths.paths])
    l2 = np.array([p.l2 for p in paths.paths])
    limits = SafetyLimits(torque_limit=(20.0, 8.0), torque_rate_limit=(4000.0, 2000.0))
    a_hat = rng.uniform(-1.0, 1.0, (N, 8)) * 3.0
    box = g.adaptation
    if box.lower_bound is not None:
        a_hat[:20] = np.where(rng.random((20, 8)) < 0.5, box.lower_bound, box.upper_bound)  # on the box
    armed = np.ones(N, bool)
    armed[20:25] = False
    latched = np.zeros(N, np.int64)
    latched[25:30] = int(Fault.VELOCITY)
    state = SupervisorState(armed=armed, arm_time=np.full(N, -ARM_RAMP_S), last_tau=np.zeros((N, 2)), latched=latched)
    singles = []
    for i in range(N):
        ctrl = AdaptiveFFC(paths.paths[i], gains=g, a_hat0=a_hat[i])
        sup = LoopSupervisor(limits, 1e-3, -ARM_RAMP_S if armed[i] else None)
        sup.state = SupervisorState(armed=bool(armed[i]), arm_time=-ARM_RAMP_S, last_tau=np.zeros(2),
                                    latched=int(latched[i]))  # fmt: skip
        singles.append((ctrl, sup))
    s = None
    held = 0
    for tick in range(2):
        t = tick * 1e-3
        q = np.column_stack([rng.uniform(math.radians(150), math.radians(200), N), rng.uniform(0.0, 1.2, N)])
        q[:10, 1] = np.radians(np.linspace(0.0, 8.0, 10))  # β between 0 and 1, β = 0, the knee guard
        qd = rng.uniform(-3.0, 3.0, (N, 2))
        if s is None:
            # Where tracking starts, as the single-leg step seeds it (the foot's velocity picks the stretch in the
            # ambiguity zones: ``GaitPath.seed``).
            s = np.array([start_phase(p, qi, None, qdi)[0] for p, qi, qdi in zip(paths.paths, q, qd)])
        ok = np.asarray(state.armed) & (np.asarray(state.latched) == 0)
        verdict, d = supervised_step_batch(q, qd, ok, s, a_hat, l1, l2, paths, g, tick == 0, t, state, limits, 1e-3)
        state = verdict.state
        for i, (ctrl, sup) in enumerate(singles):
            want, out = supervised_torque(
                ctrl, sup, PlantState(t=t, q=q[i], tau_measured=np.zeros(2)), qd[i], 1e-3, t, t, True
            )
            np.testing.assert_array_equal(verdict.tau[i], want.tau, err_msg=f"leg {i}")
            assert int(verdict.faults[i]) == int(want.faults) and int(verdict.latched[i]) == int(want.latched)
            assert bool(verdict.adapt_allowed[i]) == bool(want.adapt_allowed), f"leg {i}"
            np.testing.assert_array_equal(a_hat[i], ctrl.a_hat, err_msg=f"leg {i}")
            if out is None:
                assert not ok[i] and math.isnan(d[i])
            else:
                assert ok[i] and (s[i], d[i]) == (out.projection.s, out.projection.d), f"leg {i}"
            held += bool(ok[i]) and not bool(want.adapt_allowed)
    assert np.any(np.asarray(verdict.faults) & int(Fault.TORQUE_LIMIT)), "the limits engaged"
    assert held > 10 and np.count_nonzero(~ok) >= 10


def reference_patient_torque(model: PatientModel, gait: DesiredGait, cycle: float, phase0: float, t, q, qd):
    """sim.patient's model evaluated independently: scipy's splines for q_d(φ), inverse_dynamics for τ_ID."""
    leg = LegModel(model.leg_params())
    phase = (phase0 + t / cycle) % 1.0
    tau = np.zeros(2)
    if model.effort > 0.0:
        q_d, qd_d, qdd_d = gait.pose(phase, cycle)
        q_err = np.array([math.remainder(q_d[0] - q[0], 2 * math.pi), q_d[1] - q[1]])
        pd = model.pd_stiffness * q_err + model.pd_damping * (qd_d - qd)
        tau = model.effort * (inverse_dynamics(leg.theta, leg.l1, q_d, qd_d, qdd_d) + pd)
    if tau[1] > 0.0:
        tau[1] *= model.knee_flexion_strength
    if tau[0] < 0.0:
        tau[0] *= model.hip_flexion_strength
    for j in range(2):
        excess = abs(qd[j]) - model.spasticity_threshold
        if model.spasticity[j] > 0.0 and excess > 0.0:
            tau[j] -= model.spasticity[j] * excess * math.copysign(1.0, qd[j])
    w = 2 * math.pi * model.tremor_frequency * t
    tau += model.tremor_amplitude * np.array([math.sin(w), math.sin(w + 1.3)])
    return tau - model.passive_damping * qd


def test_patient_kernel_against_scipy_splines_and_inverse_dynamics(mode):
    rng = np.random.default_rng(4)
    bodies = [Anthropometry(body_mass=float(m), height=1.75, sex="male") for m in rng.uniform(50, 110, 4)]
    patients = []
    for i in range(12):
        walks = i % 3 != 0
        patients.append(PatientModel(
            anthropometry=bodies[i % 4], effort=float(rng.uniform(0.2, 1.0)) if walks else 0.0,
            knee_flexion_strength=float(rng.choice([1.0, 0.4])), hip_flexion_strength=float(rng.choice([1.0, 0.6])),
            spasticity=(float(rng.choice([0.0, 2.0])), float(rng.choice([0.0, 3.0]))),
            tremor_amplitude=float(rng.choice([0.0, 1.0])), passive_damping=float(rng.choice([0.0, 1.0])),
            entrainment=0.0,  # the free clock φ_0 + t / T, which the reference evaluates (entrainment: test_patient)
        ))  # fmt: skip
    batch = LegBatch(tuple(patients))
    legs = np.arange(N) % len(patients)
    sub = batch.select(legs)
    arrays = sub.patient.arrays
    gaits = {i: DesiredGait(sub.paths.paths[i], LegModel(patients[legs[i]].leg_params()).theta)
             for i in range(len(patients))}  # fmt: skip
    for t in (0.0, 0.4567, 3.21):
        q = np.column_stack([rng.uniform(2.5, 3.8, N), rng.uniform(0.0, 1.5, N)])
        q[:5, 0] += 2 * math.pi  # the hip error wraps
        qd = rng.uniform(-3.0, 3.0, (N, 2))
        got = sub.patient.torque(t, q, qd)
        for i in range(N):
            model = patients[legs[i]]
            want = reference_patient_torque(model, gaits[legs[i]], arrays.cycle_time[i], arrays.start_phase[i], t,
                                            q[i], qd[i])  # fmt: skip
            np.testing.assert_allclose(got[i], want, rtol=1e-11, atol=1e-9, err_msg=f"leg {i}")
    assert np.any(got != 0.0)


def test_fused_plant_kernel_is_the_single_leg_period_leg_by_leg(mode):
    """``plant_period`` (patient torque, then RK4 under τ + τ_p, in one pass) is ``leg_period`` for each leg,
    and equals its two halves run one after the other."""
    rng = np.random.default_rng(6)
    patients = tuple(
        # Free clocks: the two ways of computing the period below must see the same clock (an entrained one advances).
        PatientModel(
            effort=float(e), spasticity=(0.0, 3.0), tremor_amplitude=float(a), passive_damping=1.0, entrainment=0.0
        )
        for e, a in zip(rng.choice([0.0, 0.5, 1.0], 9), rng.choice([0.0, 1.0], 9))
    )
    batch = LegBatch(patients)
    sub = batch.select(np.arange(N) % len(patients))
    q = sub.q0 + rng.normal(0.0, 0.05, (N, 2))
    qd, tau = rng.uniform(-3.0, 3.0, (N, 2)), rng.uniform(-60.0, 60.0, (N, 2))
    for t in (0.0, 0.123):
        got = plant_period(sub.patient, t, q, qd, tau, sub.period, sub.substeps)
        want = np.empty((N, 2)), np.empty((N, 2)), np.empty((N, 2))
        for i in range(N):
            plant_kernels.leg_period(i, t, q, qd, tau, sub.period, sub.substeps, sub.patient.arrays, want[2], want[0],
                                     want[1])  # fmt: skip
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w)
        tau_p = sub.patient.torque(t, q, qd)
        halves = (*rk4_steps(sub.theta, sub.l1, q, qd, tau + tau_p, sub.period, sub.substeps), tau_p)
        for g, w in zip(got, halves):
            np.testing.assert_array_equal(g, w)


def test_serial_and_parallel_kernels_agree_bit_for_bit(monkeypatch):
    rng = np.random.default_rng(5)
    theta, l1, q, qd, tau = random_plant(rng)
    monkeypatch.setattr(batch_kernels, "PARALLEL_MIN_LEGS", 1)
    out = {}
    for mode in ("never", "always"):
        monkeypatch.setattr(batch_kernels, "PARALLEL", mode)
        out[mode] = rk4_steps(theta, l1, q, qd, tau, 1e-3, 4)
        out[mode + " plant"] = run_batch(
            LegBatch((PatientModel(), PatientModel(effort=0.6))).select([0, 1] * 40), 0.05
        ).q
    for a, b in zip(out["never"], out["always"]):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(out["never plant"], out["always plant"])


def test_auto_mode_measures_both_and_stays_equal(monkeypatch):
    """``auto`` alternates serial and parallel probes: the same numbers either way."""
    monkeypatch.setattr(batch_kernels, "PARALLEL_MIN_LEGS", 1)
    monkeypatch.setattr(batch_kernels, "PARALLEL", "auto")
    monkeypatch.setattr(batch_kernels, "PROBE_EVERY", 4)
    batch = LegBatch((PatientModel(), PatientModel(effort=0.6))).select([0, 1] * 40)
    got = run_batch(batch, 0.05)
    assert {"serial", "parallel"} <= set(batch_kernels.timing["plant"])
    monkeypatch.setattr(batch_kernels, "PARALLEL", "never")
    np.testing.assert_array_equal(run_batch(batch, 0.05).q, got.q)
