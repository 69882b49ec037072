"""The simulated patient: a gait clock, voluntary effort, impairments and sensor imperfections.

The patient has a gait clock of their own, a phase oscillator φ̇ = 1 / T_cycle (default: the
cycle the field's free speed c gives on the path, L / c) that entrains to the leg's rhythm, as a
patient walking in a device falls into its rhythm:

    φ̇ = 1 / T_cycle + K_e · e,   e = φ_leg − φ within ±0.25 cycle

where φ_leg is the gait phase of the desired gait nearest to the leg's joint angles (the patient's
sense of where their leg is in the step; ``plant_kernels.leg_phase_error``). When the leg moves at
cadence f the clock locks for |f − 1/T_cycle| ≤ 0.25 K_e with a phase lag e = (f − 1/T_cycle) / K_e.
K_e = 0 is the free clock φ = φ_0 + t / T_cycle. Their joint torque is

    τ_p = effort · [τ_ID(φ) + K_pd (q_d(φ) − q) + D_pd (q̇_d(φ) − q̇)]      (healthy intent)

where q_d(φ) is the desired gait (inverse kinematics of the reference path) and τ_ID its
inverse-dynamics torque with the patient's true parameters; the PD is weak (the patient's
own postural tracking) and scales with effort too, so 0 % effort is a passive leg. Impairments
then modify it: reduced knee or hip flexion strength scales the flexing part of that joint's
torque, spasticity resists velocity above a threshold,
tremor adds a sinusoid, and passive joint damping is always on. Noise (torque noise and sensor
noise) is pre-sampled per control sample from the seed, so runs are reproducible.

Signs (``conventions``): knee flexion is +q2, so a knee flexion torque is τ2 > 0; hip flexion
lowers q1 (q1 = π − thigh flexion), so a hip flexion torque is τ1 < 0.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator
from scipy.interpolate import CubicSpline

from exoffc_core.jit import entry_point
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.kinematics import inverse_kinematics
from exoffc_core.model.leg_model import LegModel, LegParams, inverse_dynamics
from exoffc_core.sim.leg_kernel import measured_angle
from exoffc_core.sim.plant_kernels import patient_arrays, patient_phase, patient_torque

GAIT_SAMPLES = 1024
"""Samples per cycle of the desired gait q_d(φ)."""
GAIT_HARMONICS = 25
"""Harmonics kept in q_d(φ): the normative data carry no more (50 samples per cycle); the foot of
q_d stays within 1 mm of the reference and τ_ID below 45 N·m at the hip for a 2.85 s cycle."""
DEFAULT_ENTRAINMENT = 1.0
"""K_e [1/s]: a patient's clock falls into the leg's rhythm with a time constant of 1 s (about a third of a
cycle), and locks to a cadence up to 0.25 K_e cycles/s from their own (module docstring)."""
MAX_ENTRAINMENT = 2.0
"""The strongest coupling accepted [1/s]: stronger, the clock would follow the device within a step, and a patient
who does whatever the device does could make any assist-as-needed figure look good."""
NOISE_BLOCK = 4096
"""Samples of noise drawn per block (block b from the generator seeded (seed, stream, b))."""


class PatientModel(BaseModel):
    """Validated settings of the simulated patient (all torques [N·m], rates [rad/s])."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    effort: float = Field(0.0, ge=0.0, le=1.0, description="voluntary effort, fraction of the healthy gait torque")
    cycle_time: float | None = Field(
        None, ge=0.5, le=10.0, description="gait cycle of the patient's clock [s] (None: L/c)"
    )
    pd_stiffness: float = Field(
        5.0, ge=0.0, le=500.0, description="patient's weak joint stiffness toward the gait [N·m/rad]"
    )
    pd_damping: float = Field(
        0.5, ge=0.0, le=50.0, description="patient's joint damping toward the gait rate [N·m·s/rad]"
    )
    knee_flexion_strength: float = Field(1.0, ge=0.0, le=1.0, description="fraction of knee flexion torque kept")
    hip_flexion_strength: float = Field(1.0, ge=0.0, le=1.0, description="fraction of hip flexion torque kept")
    spasticity: tuple[float, float] = Field(
        (0.0, 0.0), description="(hip, knee) resistance above the threshold [N·m·s/rad]"
    )
    spasticity_threshold: float = Field(0.5, ge=0.0, le=20.0, description="joint speed where spasticity starts [rad/s]")
    tremor_amplitude: float = Field(0.0, ge=0.0, le=20.0, description="tremor torque amplitude per joint [N·m]")
    tremor_frequency: float = Field(5.0, gt=0.0, le=20.0, description="tremor frequency [Hz]")
    torque_noise: float = Field(0.0, ge=0.0, le=20.0, description="white torque noise per sample, std [N·m]")
    passive_damping: float = Field(0.0, ge=0.0, le=50.0, description="passive joint damping [N·m·s/rad]")
    sensor_noise: float = Field(0.0, ge=0.0, le=0.05, description="joint angle sensor noise, std [rad]")
    encoder_counts: int | None = Field(None, ge=64, le=2**24, description="encoder counts per revolution (None: ideal)")
    anthropometry: Anthropometry | None = Field(None, description="body for the true parameters (None: paper Table 1)")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="seed of the noise streams")
    entrainment: float = Field(
        DEFAULT_ENTRAINMENT,
        ge=0.0,
        le=MAX_ENTRAINMENT,
        description="coupling of the gait clock to the leg's own phase K_e [1/s] (0: a free clock)",
    )

    @field_validator("spasticity")
    @classmethod
    def _spasticity_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not all(0.0 <= x <= 100.0 for x in v):
            raise ValueError(f"spasticity (hip, knee) must each be in [0, 100] N·m·s/rad, got {v}")
        return v

    def leg_params(self) -> LegParams:
        """The patient's true leg parameters."""
        return LegParams() if self.anthropometry is None else self.anthropometry.leg_params()


class DesiredGait:
    """Joint angles, rates and inverse-dynamics torque of the reference gait as functions of gait phase."""

    def __init__(self, path: GaitPath, theta: np.ndarray) -> None:
        s = np.linspace(0.0, path.length, 1600, endpoint=False)
        phase = np.array([path.gait_phase(x) for x in s])
        order = np.argsort(phase)
        phase, s = phase[order], s[order]
        q = inverse_kinematics(path.l1, path.l2, np.array([path.point(x) for x in s]))
        q[:, 0] = np.unwrap(q[:, 0])
        # Resample uniformly in gait phase and keep the first GAIT_HARMONICS harmonics: near heel
        # strike the reference's phase runs fast along the path (up to 32 cycles per metre), and
        # without this band limit τ_ID there would depend on the sampling (spikes of 200+ N·m).
        grid = np.arange(GAIT_SAMPLES) / GAIT_SAMPLES
        ph_ext = np.concatenate([phase - 1.0, phase, phase + 1.0])
        q_ext = np.vstack([q, q, q])
        q_grid = np.stack([np.interp(grid, ph_ext, q_ext[:, j]) for j in range(2)], axis=-1)
        spectrum = np.fft.rfft(q_grid, axis=0)
        spectrum[GAIT_HARMONICS + 1 :] = 0.0
        q_smooth = np.fft.irfft(spectrum, n=GAIT_SAMPLES, axis=0)
        ph = np.append(grid, 1.0)
        self._q = CubicSpline(ph, np.vstack([q_smooth, q_smooth[:1]]), bc_type="periodic")
        self._dq = self._q.derivative(1)
        self._ddq = self._q.derivative(2)
        self._theta = theta
        self._l1 = path.l1

    def spline_table(self) -> tuple[np.ndarray, np.ndarray]:
        """The periodic splines of q_d, q̇_d, q̈_d in the phase, as the compiled patient reads them: coefficients
        (segments, 4 + 3 + 2, 2), highest power first, and the breaks (segments + 1,)."""
        table = np.concatenate([self._q.c, self._dq.c, self._ddq.c], axis=0)
        return np.ascontiguousarray(np.transpose(table, (1, 0, 2))), np.asarray(self._q.x)

    def pose(self, phase: float, cycle_time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_d [rad], q̇_d [rad/s], q̈_d [rad/s²] at gait phase ``phase`` walking one cycle per ``cycle_time`` [s]."""
        p = phase % 1.0
        w = 1.0 / cycle_time
        return self._q(p), self._dq(p) * w, self._ddq(p) * w * w

    def torque(self, phase: float, cycle_time: float) -> np.ndarray:
        """τ_ID: the joint torque the healthy gait needs at ``phase`` [N·m]."""
        q, qd, qdd = self.pose(phase, cycle_time)
        return inverse_dynamics(self._theta, self._l1, q, qd, qdd)


@functools.lru_cache(maxsize=64)
def gait_table(path: GaitPath) -> tuple[np.ndarray, np.ndarray]:
    """``DesiredGait.spline_table`` of ``path`` (q_d(φ) depends on the path only; θ enters τ_ID when evaluated)."""
    return DesiredGait(path, np.zeros(8)).spline_table()


_ENTRY: list = []


def _patient_torque_entry(args: tuple):
    # ``patient_torque``'s compiled entry for the types ``SimulatedPatient.torque`` passes (an int, floats and a
    # ``PatientArrays`` of one leg, built by ``patient_arrays``): ``jit.entry_point`` skips numba's per-call
    # type dispatch, which on a record of 19 fields costs more than the torque.
    if not _ENTRY:
        _ENTRY.append(entry_point(patient_torque, args))
    return _ENTRY[0]


class SimulatedPatient:
    """A patient with a gait clock, acting on the leg through ``torque`` and seen through ``measure``.

    Args:
        model: Patient settings.
        path: The reference path (built for the patient's l1, l2).
        default_cycle_time: T_cycle [s] when the model gives none (L / c of the field).
        start_phase: Gait phase of the patient's clock at t = 0.
    """

    def __init__(
        self, model: PatientModel, path: GaitPath, default_cycle_time: float, start_phase: float = 0.0
    ) -> None:
        self.model = model
        self.leg = LegModel(model.leg_params())
        self.theta_tuple = tuple(float(x) for x in self.leg.theta)
        """The true parameters a as the compiled plant takes them."""
        self.cycle_time = model.cycle_time or default_cycle_time
        self.gait = DesiredGait(path, self.leg.theta)
        self._blocks: dict[tuple[int, int], np.ndarray] = {}
        self.arrays = patient_arrays([model], [self.gait.spline_table()], [0], np.asarray(self.leg.theta)[None, :],
                                     [self.leg.l1], [start_phase], [self.cycle_time])  # fmt: skip
        """This patient as the compiled plant reads it (``PatientArrays`` of one leg)."""

    @property
    def start_phase(self) -> float:
        """Gait phase of the patient's clock at t = 0."""
        return float(self.arrays.start_phase[0])

    def set_phase(self, phase: float, t: float) -> None:
        """Put the patient's clock at gait phase ``phase`` at time t [s]."""
        self.arrays.start_phase[0] = (phase - t / self.cycle_time) % 1.0
        self.arrays.clock[0] = phase % 1.0

    def phase(self, t: float) -> float:
        """The patient's own gait phase at time t [s] (the time the leg is at: an entrained clock has no other), as
        the compiled plant reads it (``plant_kernels.patient_phase``)."""
        return float(patient_phase(0, float(t), self.arrays))

    def _noise(self, stream: int, k: int) -> np.ndarray:
        b, i = divmod(k, NOISE_BLOCK)
        block = self._blocks.get((stream, b))
        if block is None:
            if len(self._blocks) > 8:
                self._blocks.clear()
            block = np.random.default_rng([self.model.seed, stream, b]).standard_normal((NOISE_BLOCK, 2))
            self._blocks[(stream, b)] = block
        return block[i]

    def torque(self, k: int, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The patient's joint torque [N·m] during control sample k (time t [s]), shape (2,) (``plant_kernels``),
        its torque noise included."""
        args = (0, float(t), float(q[0]), float(q[1]), float(qd[0]), float(qd[1]), self.arrays)
        tau = _patient_torque_entry(args)(*args)
        n0, n1 = self.torque_noise(k)
        return np.array((tau[0] + n0, tau[1] + n1))

    def torque_noise(self, k: int) -> tuple[float, float]:
        """The torque noise of control sample k [N·m] (zero without)."""
        if self.model.torque_noise <= 0.0:
            return 0.0, 0.0
        n = self.model.torque_noise * self._noise(1, k)
        return float(n[0]), float(n[1])

    @property
    def encoder_resolution(self) -> float:
        """One encoder count [rad] (0: ideal encoders)."""
        counts = self.model.encoder_counts
        return 0.0 if counts is None else 2 * math.pi / counts

    def sensor_noise(self, k: int) -> tuple[float, float]:
        """This sample's standard-normal draws of the angle noise (zero without)."""
        if self.model.sensor_noise <= 0.0:
            return 0.0, 0.0
        n = self._noise(2, k)
        return float(n[0]), float(n[1])

    def measure(self, k: int, q: np.ndarray) -> np.ndarray:
        """What the encoders report for true angles q [rad] at sample k: noise, then quantization
        (``leg_kernel.measured_angle``)."""
        n, res, sn = self.sensor_noise(k), self.encoder_resolution, self.model.sensor_noise
        return np.array([measured_angle(float(q[j]), n[j], sn, res) for j in range(2)])
