"""The Table 1 leg in MuJoCo: the 2-link planar leg as MJCF, and ``MujocoLeg``, a ``Plant`` stepped by ``mj_step``.

An optional benchmark dependency (``pip install mujoco``): the engine a researcher would
otherwise pick, run side by side with our own plant (``exoffc_core.plant.SimulatedLeg``).

Joint mapping to docs/formulation.md (the one place it is stated):

- MuJoCo's world x is our x (forward), its world z is our y (up); the sagittal plane is the
  world x–z plane and both hinges turn about the world +y axis (into the page seen with x right
  and z up). A positive rotation about +y carries +z toward +x, i.e. it is **clockwise** seen
  with x to the right and z up, and a direction at angle θ from +z is ``(sin θ, cos θ)`` in (x, z):
  docs/formulation.md's sign and zero exactly.
- Each link lies along the +z axis of its own body frame: the hip hinge angle is the thigh's
  angle from the upward vertical (``q1``; q1 = π hangs down) and the knee hinge angle is the
  shank's angle relative to the thigh (``q2``; 0 straight, > 0 flexion).
- Hence ``qpos = (q1, q2)`` [rad], ``qvel = (q̇1, q̇2)`` [rad/s] and ``ctrl = (τ1, τ2)`` [N·m]
  (motors with gear 1 on the two hinges), with no offset and no sign change.
- Link i's COM, ``p_i`` along the link and ``c_i`` perpendicular, sits at ``(−c_i, 0, p_i)`` in
  the body frame: its direction is at angle ``−z_i`` from the link, ``z_i = atan2(c_i, p_i)``, as
  docs/formulation.md's "COM direction at angle q1 − z1 (thigh) and q1 + q2 − z2 (shank)".

The model has no contacts, no joint damping, armature, friction or limits, and integrates with
MuJoCo's classical RK4 at ``timestep = period / substeps`` (0.25 ms at 1 kHz with 4 substeps,
the same steps ``SimulatedLeg`` takes).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from exoffc_core.model.leg_model import LegParams, parameter_vector
from exoffc_core.plant import NoDevice, PlantCapabilities, PlantState
from exoffc_core.runtime.loop import ControlLoop
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.sim.patient import PatientModel

AXIAL_INERTIA_FRACTION = 0.01
"""Inertia about each link's own long axis, as a fraction of I_i (never excited: the motion is planar)."""
PATIENT_EFFECTS = ("effort", "passive_damping", "torque_noise", "sensor_noise", "encoder_counts", "tremor_amplitude",
                   "spasticity")  # fmt: skip
"""``PatientModel`` fields that add a torque or a sensor effect ``MujocoLeg`` does not model."""


def _f(x: float) -> str:
    """A float written so that MuJoCo's parser reads back the same double."""
    return repr(float(x))


def mjcf_leg(params: LegParams, period: float = 1e-3, substeps: int = 4) -> str:
    """The 2-link planar leg of ``params`` as an MJCF document (joint mapping: the module docstring).

    Args:
        params: Physical parameters (lengths, masses, COM along and perpendicular, inertias, g).
        period: Control period [s].
        substeps: RK4 steps per control period (MuJoCo's ``timestep = period / substeps``).

    The inertia about the sagittal (hinge) axis is I_i about the COM; the two other principal
    moments are I_i (the other transverse axis) and ``AXIAL_INERTIA_FRACTION`` · I_i (the link's
    long axis), a slender body that satisfies MuJoCo's triangle inequality and is never excited.
    """
    if not (math.isfinite(period) and period > 0) or substeps < 1:
        raise ValueError(f"period must be > 0 s and substeps ≥ 1, got {period!r}, {substeps!r}")
    p = params
    l1, l2 = p.thigh_length, p.shank_length

    def inertial(mass: float, along: float, perp: float, inertia: float) -> str:
        diag = f"{_f(inertia)} {_f(inertia)} {_f(AXIAL_INERTIA_FRACTION * inertia)}"
        return f'<inertial pos="{_f(-perp)} 0 {_f(along)}" mass="{_f(mass)}" diaginertia="{diag}"/>'

    return f"""<mujoco model="exoffc_leg">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{_f(period / substeps)}" integrator="RK4" gravity="0 0 {_f(-p.gravity)}">
    <flag contact="disable"/>
  </option>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0" armature="0" frictionloss="0" limited="false"/>
    <geom type="capsule" size="0.02" contype="0" conaffinity="0" group="1"/>
    <motor gear="1" ctrllimited="false"/>
  </default>
  <worldbody>
    <body name="thigh" pos="0 0 0">
      <joint name="hip"/>
      {inertial(p.thigh_mass, p.thigh_com_along, p.thigh_com_perp, p.thigh_inertia)}
      <geom name="thigh" fromto="0 0 0 0 0 {_f(l1)}" rgba="0.3 0.5 0.8 1"/>
      <body name="shank" pos="0 0 {_f(l1)}">
        <joint name="knee"/>
        {inertial(p.shank_mass, p.shank_com_along, p.shank_com_perp, p.shank_inertia)}
        <geom name="shank" fromto="0 0 0 0 0 {_f(l2)}" rgba="0.8 0.5 0.3 1"/>
        <site name="foot" pos="0 0 {_f(l2)}"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="hip" joint="hip"/>
    <motor name="knee" joint="knee"/>
  </actuator>
</mujoco>
"""


class MujocoLeg(NoDevice):
    """The leg of ``params`` stepped by MuJoCo: a ``Plant`` with ``SimulatedLeg``'s semantics for a passive patient.

    ``read`` reports the true state (ideal encoders: ``q`` = ``q_true``), the torque held since
    the last ``apply`` and a zero patient torque; ``apply`` holds τ for one period and advances
    the simulation by ``substeps`` calls of ``mj_step`` (one ``mj_step(..., nstep)``); the
    timestamp is ticks × period, as ``SimulatedLeg``'s.

    Args:
        params: Physical parameters (Table 1 by default).
        rate_hz: Control rate [Hz]; each ``apply`` advances the simulation by 1 / rate_hz.
        q0: Initial joint angles [rad] (default (170°, 25°)).
        substeps: MuJoCo RK4 steps per control period.
    """

    capabilities = PlantCapabilities(simulated_patient=True, ticks_are_time=True, device=False)
    pushing = False

    def __init__(
        self,
        params: LegParams | None = None,
        rate_hz: float = 1000.0,
        q0: np.ndarray | None = None,
        substeps: int = 4,
    ) -> None:
        self.params = params if params is not None else LegParams()
        self.period = 1.0 / rate_hz
        self.substeps = substeps
        self.model = mujoco.MjModel.from_xml_string(mjcf_leg(self.params, self.period, substeps))
        self.data = mujoco.MjData(self.model)
        theta = parameter_vector(self.params)
        theta.setflags(write=False)
        self._theta = theta
        self._closed = False
        self.reset(np.radians([170.0, 25.0]) if q0 is None else np.asarray(q0, dtype=float))

    @property
    def theta(self) -> np.ndarray:
        """The true parameter vector a of this leg (Eq. 27), shape (8,)."""
        return self._theta

    def true_parameters(self) -> np.ndarray:
        return np.array(self._theta)

    def describe_patient(self) -> dict:
        return {"model": "passive ideal leg", "params": dataclasses.asdict(self.params)}

    @property
    def integrator(self) -> str:
        """What steps the plant, e.g. "MuJoCo 3.x mj_step, RK4, 4 × 0.25 ms per 1 ms tick"."""
        name = mujoco.mjtIntegrator(self.model.opt.integrator).name.removeprefix("mjINT_")
        return (f"MuJoCo {mujoco.__version__} mj_step, {name}, {self.substeps} × {self.model.opt.timestep * 1e3:g} ms "
                f"per {self.period * 1e3:g} ms tick")  # fmt: skip

    def reset(self, q: np.ndarray) -> None:
        """At rest at q [rad], time 0, zero torque."""
        q = np.asarray(q, dtype=float)
        if q.shape != (2,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be two finite joint angles [rad], got {q!r}")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0
        self.data.ctrl[:] = 0.0
        self._k = 0
        self.t = 0.0
        self._tau = np.zeros(2)

    def read(self) -> PlantState:
        """The state now: q = q_true [rad], qd_true [rad/s], the held torque [N·m], patient torque 0."""
        q = self.data.qpos.copy()
        return PlantState(
            t=self.t,
            q=q,
            tau_measured=self._tau.copy(),
            q_true=q.copy(),
            qd_true=self.data.qvel.copy(),
            tau_patient=np.zeros(2),
        )

    def apply(self, tau: np.ndarray) -> None:
        """Hold τ [N·m] for one period: ``substeps`` MuJoCo RK4 steps."""
        if self._closed:
            raise RuntimeError("the MuJoCo leg is closed")
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (2,) or not np.all(np.isfinite(tau)):
            raise ValueError(f"tau must be 2 finite torques [N·m], got {tau!r}")
        self._tau = tau.copy()
        self.data.ctrl[:] = tau
        mujoco.mj_step(self.model, self.data, self.substeps)
        self._k += 1
        self.t = self._k * self.period

    def close(self) -> None:
        """Zero torque; the leg refuses further commands (idempotent)."""
        self._tau = np.zeros(2)
        self.data.ctrl[:] = 0.0
        self._closed = True


def mujoco_loop(config: LoopConfig, clock=None, substeps: int = 4) -> ControlLoop:
    """``loop_process.build_loop``'s simulated session with ``MujocoLeg`` as the plant.

    The patient must be passive and ideal (the MuJoCo leg has no patient model); commands and
    queries that need ``SimulatedLeg``'s patient (SetPatient, Push, ``status``, ``settings``) are
    not supported.
    """
    p, ideal = config.patient, PatientModel()
    active = [name for name in PATIENT_EFFECTS if getattr(p, name) != getattr(ideal, name)]
    if active:
        raise ValueError(f"the MuJoCo leg models a passive leg with ideal sensors only; the patient sets {active}")
    plant = MujocoLeg(p.leg_params(), config.rate_hz, np.asarray(config.q0), substeps)
    return build_loop(config, clock, plant=plant)
