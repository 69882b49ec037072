"""The simulated leg: the patient's true leg under its own torque, behind the ``Plant`` contract.

``apply`` advances the simulation by one control period (the plant's clock is simulated time).
"""

from __future__ import annotations

import math
from typing import Protocol, cast

import numpy as np

from exoffc_core.conventions import direction
from exoffc_core.jit import entry_point
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.plant import NoDevice, Plant, PlantCapabilities, PlantState
from exoffc_core.sim.leg_kernel import LEG_STATE, advance_leg
from exoffc_core.sim.patient import PatientModel, SimulatedPatient


class SimulatedLeg(NoDevice):
    """The patient's true leg (Table 1 or de Leva anthropometry) under the simulated patient's own torque.

    Args:
        path: The reference path (built for the patient's l1, l2), for the patient's gait.
        patient: Patient model (default: passive Table 1 leg).
        rate_hz: Control rate [Hz]; each ``apply`` advances the simulation by 1 / rate_hz.
        q0: Initial joint angles [rad].
        default_cycle_time: The patient's gait cycle when the model gives none [s] (L / c).
        substeps: RK4 substeps per control period.
        end_stops: (q_min, q_max) of a device's mechanical end stops [rad] (None: no stops, the
            leg's own range is unbounded). A joint that reaches a stop stays on it with its outward
            velocity lost (a perfectly inelastic stop), as on a device whose range is mechanical.
    """

    capabilities = PlantCapabilities(simulated_patient=True, ticks_are_time=True, device=False)

    def __init__(
        self,
        path: GaitPath,
        patient: PatientModel | None = None,
        rate_hz: float = 1000.0,
        q0: np.ndarray | None = None,
        default_cycle_time: float = 2.8,
        substeps: int = 4,
        end_stops: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self.path = path
        self.end_stops = None if end_stops is None else _validated_stops(end_stops)
        self._stops = self.end_stops or (np.zeros(2), np.zeros(2))
        self.period = 1.0 / rate_hz
        self.substeps = substeps
        self._default_cycle = default_cycle_time
        self._closed = False
        self.x = np.zeros(LEG_STATE)
        """The leg's state (``leg_kernel``): true q, q̇, the torques of the last period, the push's force."""
        self.counter = np.zeros(2, np.int64)
        """The control sample k (t = k T) and the sample at which the push ends."""
        self.patient: SimulatedPatient = self.prepare_patient(patient or PatientModel())
        self.reset(np.radians([170.0, 25.0]) if q0 is None else np.asarray(q0, dtype=float))
        self._entry: list = []
        self._compile()

    def _compile(self) -> None:
        # The compiled period (sim.leg_kernel) compiles, or loads from numba's cache, here, before any tick, with
        # the argument types every tick passes; it runs on a copy, so the state (the patient's clock too) is untouched.
        x, counter, clock = self.x, self.counter, self.patient.arrays.clock.copy()
        self.x, self.counter = x.copy(), counter.copy()
        self._advance(0.0, 0.0)
        self.read()
        self.x, self.counter = x, counter
        self.patient.arrays.clock[:] = clock

    def advance_arguments(self, tau0: float, tau1: float) -> tuple:
        """``leg_kernel.advance_leg``'s arguments for holding (τ0, τ1) [N·m] over the next period (each of the one
        type its compiled entry takes); the loop's compiled tick passes the same."""
        p = self.patient
        n0, n1 = p.torque_noise(int(self.counter[0]))
        stops = self._stops
        return (self.x, self.counter, tau0, tau1, n0, n1, p.arrays, p.theta_tuple, p.leg.l1, p.leg.l2, self.period,
                self.substeps, self.end_stops is not None, stops[0], stops[1])  # fmt: skip

    def _advance(self, tau0: float, tau1: float) -> None:
        args = self.advance_arguments(tau0, tau1)
        if not self._entry:
            self._entry.append(entry_point(advance_leg, args))
        self._entry[0](*args)

    def prepare_patient(self, patient: PatientModel) -> SimulatedPatient:
        """Build (slowly: its desired gait) the simulated patient for ``set_patient``; touches no state."""
        params = patient.leg_params()
        if abs(params.thigh_length - self.path.l1) > 1e-9 or abs(params.shank_length - self.path.l2) > 1e-9:
            raise ValueError(
                f"the patient's leg ({params.thigh_length:.4f}, {params.shank_length:.4f}) m does not match the path "
                f"({self.path.l1:.4f}, {self.path.l2:.4f}) m; build the path for this patient"
            )
        return SimulatedPatient(patient, self.path, self._default_cycle)

    def set_patient(self, patient: PatientModel, prepared: SimulatedPatient | None = None) -> None:
        """Replace the patient model (the leg lengths must match the path); the gait clock keeps its phase."""
        if prepared is None or prepared.model != patient:
            prepared = self.prepare_patient(patient)
        start = self.patient.phase(self.t)
        self.patient = prepared
        self.patient.set_phase(start, self.t)

    @property
    def t(self) -> float:
        """Simulated time [s]: k T."""
        return int(self.counter[0]) * self.period

    @property
    def theta(self) -> np.ndarray:
        """The true parameter vector a of this leg."""
        return self.patient.leg.theta

    def true_parameters(self) -> np.ndarray:
        return np.array(self.patient.leg.theta, dtype=float)

    def describe_patient(self) -> dict:
        return self.patient.model.model_dump(mode="json")

    def reset(self, q: np.ndarray) -> None:
        """At rest at q [rad]; the patient's clock restarts at the gait phase of the nearest path point."""
        q = np.asarray(q, dtype=float)
        if q.shape != (2,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be two finite joint angles [rad], got {q!r}")
        self.x[:] = 0.0
        self.x[0:2] = q
        self.counter[:] = 0
        self.patient.set_phase(self.path.project(self.patient.leg.foot(q)).phase, 0.0)

    def push(self, force: float, angle: float, duration: float) -> None:
        """An external force [N] at the foot along ``angle`` [rad] (clockwise from +y) for ``duration`` [s]."""
        # Counted in control samples: comparing floating-point times would add a tick now and then.
        self.x[8:10] = force * direction(angle)
        self.counter[1] = self.counter[0] + round(duration / self.period)

    @property
    def pushing(self) -> bool:
        return bool(self.counter[0] < self.counter[1])

    def read(self) -> PlantState:
        x = self.x
        return PlantState(
            t=self.t,
            q=self.patient.measure(int(self.counter[0]), x[0:2]),
            tau_measured=x[4:6].copy(),
            q_true=x[0:2].copy(),
            qd_true=x[2:4].copy(),
            tau_patient=x[6:8].copy(),
        )

    def apply(self, tau: np.ndarray) -> None:
        """Hold τ for one period and advance the simulation by it (``leg_kernel.advance_leg``)."""
        if self._closed:
            raise RuntimeError("the simulated leg is closed")
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (2,) or not (math.isfinite(tau[0]) and math.isfinite(tau[1])):
            raise ValueError(f"tau must be 2 finite torques [N·m], got {tau!r}")
        self._advance(float(tau[0]), float(tau[1]))

    def close(self) -> None:
        self.x[4:6] = 0.0
        self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed


def _validated_stops(end_stops: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    q_min, q_max = (np.asarray(x, dtype=float) for x in end_stops)
    if q_min.shape != (2,) or q_max.shape != (2,) or not np.all(np.isfinite(q_min) & np.isfinite(q_max)):
        raise ValueError(f"end_stops must be (q_min, q_max), two finite angles each [rad], got {end_stops!r}")
    if not np.all(q_min < q_max):
        raise ValueError(f"each end stop's q_min must lie below its q_max, got {q_min!r}, {q_max!r}")
    return q_min, q_max


class PatientPlant(Plant, Protocol):
    """A plant with a simulated patient in it (``capabilities.simulated_patient``): what only a simulation can do."""

    def prepare_patient(self, patient: PatientModel) -> SimulatedPatient:
        """Build (slowly) the simulated patient for ``set_patient``; touches no state."""

    def set_patient(self, patient: PatientModel, prepared: SimulatedPatient | None = None) -> None:
        """Replace the patient model; the gait clock keeps its phase."""

    def push(self, force: float, angle: float, duration: float) -> None:
        """An external force [N] at the foot along ``angle`` [rad] for ``duration`` [s]."""


def patient_plant(plant: Plant) -> PatientPlant:
    """``plant`` as a ``PatientPlant``; raises ``ValueError`` when no simulated patient is in it (hardware)."""
    if not plant.capabilities.simulated_patient:
        raise ValueError("this needs a simulated patient; the plant is hardware")
    return cast(PatientPlant, plant)
