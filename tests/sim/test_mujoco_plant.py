"""Our leg dynamics against MuJoCo's, an independent rigid-body engine (``benchmarks/mujoco_leg.py``).

(a) MuJoCo's mass matrix, bias force (Coriolis + gravity), forward dynamics and body positions of
the MJCF leg equal ours (``leg_model``, ``kinematics``) at random states of several legs;
(b) open-loop runs of ``SimulatedLeg`` and ``MujocoLeg`` (both classical RK4 at 0.25 ms) agree to
a roundoff bound derived from the run's own sensitivity; (c) the single-leg ``ControlLoop``
converges the same with either plant. ``mujoco`` is a test dependency: nothing here is skipped.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import zlib
from pathlib import Path
from types import ModuleType

import mujoco
import numpy as np
import pytest

from exoffc_core import GaitPath, LegParams
from exoffc_core.control.gains import FieldGains
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.model.kinematics import foot_position
from exoffc_core.model.leg_model import coriolis_matrix, forward_dynamics, gravity_vector, mass_matrix, parameter_vector
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.plant import check_plant
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.telemetry import column
from exoffc_core.sim.simulated_leg import SimulatedLeg


def _load_mujoco_leg() -> ModuleType:
    """``benchmarks/mujoco_leg.py`` (the benchmarks folder is scripts, not a package)."""
    file = Path(__file__).resolve().parents[2] / "benchmarks" / "mujoco_leg.py"
    spec = importlib.util.spec_from_file_location("mujoco_leg", file)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


mj_leg = _load_mujoco_leg()
MujocoLeg, mjcf_leg, mujoco_loop = mj_leg.MujocoLeg, mj_leg.mjcf_leg, mj_leg.mujoco_loop

EPS = float(np.finfo(float).eps)
RTOL_DYNAMICS = 1e-9
"""Relative agreement of M, the bias force and q̈ (what is observed is ~1e-15: roundoff)."""
Q0_SWING = np.radians([150.0, 40.0])
"""Start of the open-loop runs: thigh 30° forward of hanging, knee flexed 40° (a wide swing)."""


def legs() -> list[tuple[str, LegParams]]:
    """Table 1, Table 1 without the perpendicular COM offsets, de Leva bodies, and random legs."""
    out = [("table1", LegParams()), ("no_offsets", LegParams(thigh_com_perp=0.0, shank_com_perp=0.0))]
    out += [(f"de_leva_{h}_{s}", Anthropometry(body_mass=m, height=h, sex=s).leg_params())
            for m, h, s in ((55.0, 1.62, "female"), (90.0, 1.90, "male"))]  # fmt: skip
    rng = np.random.default_rng(7)
    for i in range(3):
        l1, l2 = rng.uniform(0.3, 0.6, 2)
        out.append((f"random_{i}", LegParams(
            thigh_length=l1, shank_length=l2, thigh_mass=rng.uniform(3, 15), shank_mass=rng.uniform(1, 8),
            thigh_com_along=rng.uniform(0.2, 0.6) * l1, shank_com_along=rng.uniform(0.2, 0.6) * l2,
            thigh_com_perp=rng.uniform(-0.08, 0.08), shank_com_perp=rng.uniform(-0.08, 0.08),
            thigh_inertia=rng.uniform(0.02, 0.3), shank_inertia=rng.uniform(0.01, 0.1), gravity=rng.uniform(0, 12),
        )))  # fmt: skip
    return out


def full_mass_matrix(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """MuJoCo's dense M(q) after ``mj_forward`` (``mj_fullM``; its signature changed in MuJoCo 4)."""
    M = np.zeros((model.nv, model.nv))
    if hasattr(data, "qM"):
        mujoco.mj_fullM(model, M, data.qM)  # MuJoCo 3.x
    else:
        mujoco.mj_fullM(model, data, M)
    return M


# -- (a) the model, state by state ------------------------------------------------------------


@pytest.mark.parametrize(("name", "params"), legs(), ids=[n for n, _ in legs()])
def test_mujoco_dynamics_equal_ours_at_random_states(name: str, params: LegParams):
    """M(q), C(q, q̇) q̇ + G(q), q̈ under torque, the COMs and the foot: MuJoCo's equal ours to 1e-9 relative."""
    model = mujoco.MjModel.from_xml_string(mjcf_leg(params))
    data = mujoco.MjData(model)
    theta, l1, l2 = parameter_vector(params), params.thigh_length, params.shank_length
    z1 = math.atan2(params.thigh_com_perp, params.thigh_com_along)
    z2 = math.atan2(params.shank_com_perp, params.shank_com_along)
    lc1 = math.hypot(params.thigh_com_along, params.thigh_com_perp)
    lc2 = math.hypot(params.shank_com_along, params.shank_com_perp)
    thigh, shank = model.body("thigh").id, model.body("shank").id
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    for _ in range(200):
        q, qd, tau = rng.uniform(-math.pi, math.pi, 2), rng.normal(0.0, 4.0, 2), rng.normal(0.0, 30.0, 2)
        data.qpos[:], data.qvel[:], data.ctrl[:] = q, qd, tau
        mujoco.mj_forward(model, data)
        M = mass_matrix(theta, l1, q)
        np.testing.assert_allclose(full_mass_matrix(model, data), M, rtol=0, atol=RTOL_DYNAMICS * np.abs(M).max())
        Cqd, G = coriolis_matrix(theta, l1, q, qd) @ qd, gravity_vector(theta, q)
        scale = np.abs(Cqd).max() + np.abs(G).max() + 1e-300  # the size of the summands, not of their sum
        np.testing.assert_allclose(data.qfrc_bias, Cqd + G, rtol=0, atol=RTOL_DYNAMICS * scale)
        qdd = forward_dynamics(theta, l1, q, qd, tau)
        np.testing.assert_allclose(data.qacc, qdd, rtol=0, atol=RTOL_DYNAMICS * (np.abs(qdd).max() + 1.0))
        # Geometry: MuJoCo's world (x, z) is our (x, y); COM directions at q1 − z1 and q1 + q2 − z2.
        knee = l1 * np.array([math.sin(q[0]), math.cos(q[0])])
        com1 = lc1 * np.array([math.sin(q[0] - z1), math.cos(q[0] - z1)])
        com2 = knee + lc2 * np.array([math.sin(q[0] + q[1] - z2), math.cos(q[0] + q[1] - z2)])
        for got, want in ((data.xipos[thigh], com1), (data.xipos[shank], com2), (data.xpos[shank], knee),
                          (data.site("foot").xpos, foot_position(l1, l2, q))):  # fmt: skip
            np.testing.assert_allclose(got[[0, 2]], want, rtol=0, atol=1e-12)
            assert abs(got[1]) < 1e-15


def test_the_mjcf_is_the_plant_the_brief_asks_for():
    """RK4 at period / substeps, gravity along −z, no contacts, no damping/armature/friction, two hinges."""
    params = LegParams(gravity=9.5)
    model = mujoco.MjModel.from_xml_string(mjcf_leg(params, period=2e-3, substeps=5))
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.opt.timestep == pytest.approx(4e-4, rel=1e-15)
    np.testing.assert_array_equal(model.opt.gravity, [0.0, 0.0, -9.5])
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert model.nq == model.nv == model.nu == 2 and model.ngeom == 2
    assert np.all(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    for name in ("dof_damping", "dof_armature", "dof_frictionloss"):
        np.testing.assert_array_equal(getattr(model, name), 0.0)
    assert not np.any(model.jnt_limited)
    np.testing.assert_allclose(model.body_mass[1:], [params.thigh_mass, params.shank_mass], rtol=1e-15)
    np.testing.assert_allclose(model.body_inertia[1:, 1], [params.thigh_inertia, params.shank_inertia], rtol=1e-15)


def test_mujoco_leg_passes_the_plant_check():
    check_plant(MujocoLeg())


# -- (b) open-loop runs -----------------------------------------------------------------------


def torque_sequence(n: int, seed: int = 1) -> np.ndarray:
    """A seeded, varied joint torque sequence [N·m], shape (n, 2) (as in test_plant)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)[:, None]
    return 8.0 * np.sin(2 * np.pi * k / np.array([700.0, 430.0])) + 3.0 * rng.standard_normal((n, 2))


def states(plant, taus: np.ndarray) -> np.ndarray:
    """(q1, q2, q̇1, q̇2) after reset and after each command of ``taus``, shape (n + 1, 4)."""
    out = []
    for tau in (*taus, None):
        s = plant.read()
        out.append(np.concatenate([s.q_true, s.qd_true]))
        if tau is not None:
            plant.apply(tau)
    return np.array(out)


def roundoff_bound(path: GaitPath, taus: np.ndarray, substeps: int) -> tuple[float, float]:
    """(bound, sensitivity): how far two correct RK4 implementations of the same ODE may drift apart.

    Each of the two implementations rounds every substep's state update differently, by at most a
    few ulps of the state: ≤ 4 ε max|x| per substep each (the RK4 sum of four stages). An error
    injected at any time grows by at most the run's sensitivity S = max_t |∂x(t)/∂q0| (measured
    here by finite differences of our own plant, δ = 1e-7 rad on each angle). Adding the errors of
    all N = ticks × substeps substeps linearly (no cancellation, as if they all lined up):
    bound = 2 · 4 ε · max|x| · S · N. Roundoff accumulates more like √N in practice, so the
    bound is conservative by orders of magnitude; a true modelling difference is not (see the
    negative control below).
    """
    base = states(SimulatedLeg(path, q0=Q0_SWING), taus)
    delta = 1e-7
    sens = max(
        float(np.abs(states(SimulatedLeg(path, q0=Q0_SWING + delta * e), taus) - base).max()) / delta for e in np.eye(2)
    )
    return 8.0 * EPS * float(np.abs(base).max()) * sens * len(taus) * substeps, sens


@pytest.mark.parametrize("kind", ["passive", "torque"])
def test_open_loop_runs_agree_with_mujoco(path: GaitPath, kind: str):
    """2 s from (150°, 40°) at rest, passive or under a varied torque: SimulatedLeg and MujocoLeg agree."""
    n = 2000
    taus = np.zeros((n, 2)) if kind == "passive" else torque_sequence(n)
    ours = states(SimulatedLeg(path, q0=Q0_SWING), taus)
    theirs = states(MujocoLeg(q0=Q0_SWING), taus)
    bound, sens = roundoff_bound(path, taus, substeps=4)
    diff = float(np.abs(ours - theirs).max())
    assert np.ptp(ours[:, 0]) > 0.5 and np.ptp(ours[:, 1]) > 0.5  # a wide swing, not a leg at rest
    assert 1e-10 < bound < 1e-7, f"bound {bound:.2e} (sensitivity {sens:.1f}): the derivation no longer fits"
    assert diff <= bound, f"max state difference {diff:.3e} > roundoff bound {bound:.3e}"
    # Negative control: a MuJoCo leg whose shank is 1 ppm heavier is told apart by this bound.
    heavier = MujocoLeg(LegParams(shank_mass=LegParams().shank_mass * (1 + 1e-6)), q0=Q0_SWING)
    assert float(np.abs(ours - states(heavier, taus)).max()) > 100 * bound


# -- (c) the closed loop ----------------------------------------------------------------------

CLOSED_LOOP_SECONDS = 11.5
"""Four gait cycles of the default gains (c = 0.5 m/s, ≈ 2.8 s per cycle)."""
RMS_TOLERANCE = 1e-6
"""[m] per-cycle RMS |d| agreement. The plants differ by roundoff only (≤ 1e-9 rad over 2 s,
test (b)), and the foot moves ≤ l1 + l2 < 1 m per rad, so d differs by ~1e-9 m unless roundoff
flips a discrete event (the tunnel edge, a torque clamp, a cycle boundary); 1 µm is 1000× that
and still 2000× below the 2–10 mm being compared."""


@pytest.mark.slow
def test_closed_loop_converges_alike_with_mujoco():
    """build_loop's single-leg loop and the same loop around MujocoLeg: the same cycles, RMS |d| to 1 µm."""
    config = LoopConfig()
    ours, theirs = build_loop(config, clock=FakeClock()), mujoco_loop(config, clock=FakeClock())
    assert isinstance(theirs.plant, MujocoLeg) and isinstance(ours.plant, SimulatedLeg)
    for a_, b_ in (
        (theirs.supervisor.limits, ours.supervisor.limits),
        (theirs.controller.gains, ours.controller.gains),
    ):
        assert a_.model_dump(mode="json") == b_.model_dump(mode="json")
    assert theirs.controller.mode == ours.controller.mode and theirs.ramp_seconds == ours.ramp_seconds
    np.testing.assert_array_equal(theirs.controller.a_hat, ours.controller.a_hat)
    np.testing.assert_array_equal(theirs.plant.theta, ours.plant.theta)
    for loop in (ours, theirs):
        loop.run_for(CLOSED_LOOP_SECONDS)
    a, b = ours.completed_cycles, theirs.completed_cycles
    assert len(a) == len(b) >= 3
    rms_a, rms_b = np.array([c.rms_abs_d for c in a]), np.array([c.rms_abs_d for c in b])
    np.testing.assert_allclose(rms_b, rms_a, rtol=0, atol=RMS_TOLERANCE)
    np.testing.assert_allclose([c.duration for c in b], [c.duration for c in a], rtol=0, atol=1.5e-3)
    assert rms_b[-1] < 0.5 * rms_b[0] and rms_b[-1] < 5e-3  # it converges (≈ 9 mm → ≈ 3 mm)
    qa, qb = column(ours.history(), "q"), column(theirs.history(), "q")
    assert float(np.abs(qa - qb).max()) < 1e-6
    for loop in (ours, theirs):
        loop.close()


def _heavier(p: LegParams) -> LegParams:
    """30 % more mass and inertia in both segments, the centres of mass 15 % farther along them and half as far off
    their axes: a patient nobody tuned for."""
    return p.model_copy(update={
        "thigh_mass": 1.3 * p.thigh_mass, "shank_mass": 1.3 * p.shank_mass, "thigh_inertia": 1.3 * p.thigh_inertia,
        "shank_inertia": 1.3 * p.shank_inertia, "thigh_com_along": 1.15 * p.thigh_com_along,
        "shank_com_along": 1.15 * p.shank_com_along, "thigh_com_perp": 0.5 * p.thigh_com_perp,
        "shank_com_perp": 0.5 * p.shank_com_perp,
    })  # fmt: skip


@pytest.mark.slow
def test_a_heavier_patient_walks_the_whole_step_within_3_mm_by_cycle_8_on_mujoco():
    """Issue 15's untuned patient on the independent engine: the ``natural`` set on the whole-step reference, â(0) = 0
    (adaptive mode), the loop's q̇ estimator, from (170°, 25°). Measured: 1.40 mm in cycle 8 (Table 1's leg 1.08)."""
    config = LoopConfig(gains=FieldGains.natural(), path=PathChoice(reference="whole_step"), history_seconds=2.0)
    heavy = _heavier(LegParams())
    assert heavy.thigh_mass == pytest.approx(12.94, abs=0.01)
    loop = build_loop(config, clock=FakeClock(), plant=MujocoLeg(heavy, config.rate_hz, np.asarray(config.q0), 4))
    assert np.abs(loop.controller.a_hat).max() == 0.0
    loop.run_for(24.0)
    rms = [c.rms_abs_d for c in loop.completed_cycles]
    loop.close()
    assert len(rms) >= 8
    assert max(rms[7:]) <= 3e-3, rms
