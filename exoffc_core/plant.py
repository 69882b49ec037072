"""The plant contract and the conformance check every plant must pass.

Data flows one way: ``read()`` gives the sensors, the loop computes a torque, ``apply(tau)``
sends it. For the simulated leg, ``apply`` also advances the simulation by one control period
(the plant's clock is simulated time); a hardware plant's clock is the device's timestamp.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclasses.dataclass(frozen=True, slots=True)
class PlantState:
    """What the sensors report at one instant."""

    t: float
    """Timestamp on the plant's clock [s]."""
    q: np.ndarray
    """Measured joint angles (encoders) [rad], shape (2,)."""
    tau_measured: np.ndarray
    """Joint torque the actuators are producing [N·m], shape (2,)."""
    q_true: np.ndarray | None = None
    """True joint angles [rad] (simulation only)."""
    qd_true: np.ndarray | None = None
    """True joint rates [rad/s] (simulation only)."""
    tau_patient: np.ndarray | None = None
    """The simulated patient's torque over the last period [N·m] (simulation only)."""
    qd: np.ndarray | None = None
    """Joint rates measured by the device on its own clock [rad/s] (None: the loop estimates q̇ from q)."""
    device_stop: bool = False
    """The device's stop button is pressed or its emergency stop has cut power."""
    device_fault: bool = False
    """The device reports a fault (any of its fault bits)."""

    def __post_init__(self) -> None:
        for name in ("q", "tau_measured", "q_true", "qd_true", "tau_patient", "qd"):
            v = getattr(self, name)
            if v is not None:
                v.setflags(write=False)  # a reading is a fact: nobody downstream edits it


@dataclasses.dataclass(frozen=True, slots=True)
class PlantCapabilities:
    """What a plant can do beyond read and apply. The loop asks these, never which plant it has."""

    simulated_patient: bool
    """A simulated patient is in it: the pose can be reset, the patient changed or pushed and time run
    faster; its true parameters are known; a pause holds it still; it starts armed (no one is strapped in)."""
    ticks_are_time: bool
    """Each ``apply`` advances the plant by exactly one period (a simulation, a lockstep device): the
    supervisor's clock is then ticks × T, so a stalled host is not mistaken for a lost device."""
    device: bool
    """A device behind a link: a watchdog on its states, its enable and stop, its limits and calibration."""
    state_gap: float = 0.0
    """[s] how late the device declares its states may come (its CONFIG): a state older than the watchdog time
    gives zero torque (STALE) and latches WATCHDOG only past this. 0: no later than the watchdog time."""

    @property
    def source(self) -> str:
        """ "simulated" or "hardware", as a user reads it."""
        return "simulated" if self.simulated_patient else "hardware"


@runtime_checkable
class Plant(Protocol):
    """A hip-knee leg the loop can drive: simulated (``sim.SimulatedLeg``) or hardware (``hardware.HardwareLink``).

    The device hooks (``enable`` … ``link_status``) are part of the contract for every plant: a
    simulation implements them as no-ops (``NoDevice``), so the loop drives any plant the same way.
    """

    period: float
    """Control period the plant expects [s]."""
    enable: bool
    """Torque output wanted: the loop sets it from the supervisor's arming, every tick."""
    stop: bool
    """Stop request sent to the device, from STOP until an operator's reset."""

    @property
    def capabilities(self) -> PlantCapabilities:
        """What this plant can do (may change once a device has told its mode)."""

    @property
    def calibrated(self) -> bool:
        """The device's encoders are referenced (the loop refuses to arm otherwise)."""

    @property
    def last_valid_time(self) -> float | None:
        """Time of the last valid state, on the loop clock's time base [s] (None: none yet, or no link)."""

    @property
    def pushing(self) -> bool:
        """An external push acts on the leg now (simulation only)."""

    def reset(self, q: np.ndarray) -> None:
        """Put the leg at rest at q [rad] (hardware: refuse)."""

    def read(self) -> PlantState:
        """The latest sensor state."""

    def apply(self, tau: np.ndarray) -> None:
        """Command joint torques [N·m], shape (2,), held until the next call."""

    def close(self) -> None:
        """Command zero torque and free every resource (idempotent)."""

    def heartbeat(self) -> object:
        """Keep the link alive without torque and take in a fresh state (no-op without a link)."""

    def rebaseline(self) -> None:
        """After an operator's reset: take the next frame as the new baseline of the link's checks."""

    def check_limits(self, q_min: Sequence[float], q_max: Sequence[float], torque_limit: Sequence[float]) -> str:
        """ "" when these host limits [rad, N·m] lie inside the device's, else why not."""

    def link_status(self) -> dict[str, Any] | None:
        """JSON-friendly state of the link for a dashboard (None: no link)."""

    def true_parameters(self) -> np.ndarray | None:
        """The leg's true parameter vector a, shape (8,) (None where it is not known: hardware)."""

    def describe_patient(self) -> dict[str, Any] | None:
        """The simulated patient's model, JSON-friendly (None: a real patient)."""


class NoDevice:
    """The device hooks of ``Plant`` as no-ops, for plants with no device behind a link (simulations)."""

    enable = False
    stop = False
    calibrated = True
    last_valid_time: float | None = None

    def heartbeat(self) -> bool:
        return True

    def rebaseline(self) -> None:
        pass

    def check_limits(self, q_min: Sequence[float], q_max: Sequence[float], torque_limit: Sequence[float]) -> str:
        return ""

    def link_status(self) -> dict[str, Any] | None:
        return None


def _require(condition: object, rule: str) -> None:
    # Explicit, not ``assert``: the check must hold under ``python -O`` too.
    if not condition:
        raise AssertionError(f"plant contract: {rule}")


def check_plant(plant: Plant, q0: np.ndarray | None = None, ticks: int = 50) -> None:
    """Conformance check any plant must pass (raises AssertionError naming the failed rule).

    The capabilities and the device hooks answer with the right types (a simulation's as no-ops, a
    device's with its link status); shapes and units of the state; timestamps increase by about
    one period per applied command; zero torque is accepted; for a simulated plant, a reset and
    the same commands reproduce the same states exactly (determinism); ``close`` is idempotent
    and leaves the plant unusable.
    """
    _require(isinstance(plant, Plant), "the plant does not implement the Plant protocol")
    _require(plant.period > 0 and math.isfinite(plant.period), "period must be a positive time [s]")
    q0 = np.radians([175.0, 20.0]) if q0 is None else q0

    caps = plant.capabilities
    _require(isinstance(caps, PlantCapabilities), "capabilities is a PlantCapabilities")
    _require(isinstance(plant.check_limits((0.0, 0.0), (1.0, 1.0), (1.0, 1.0)), str), "check_limits returns a str")
    status = plant.link_status()
    _require(status is None or isinstance(status, dict), "link_status returns a dict or None")
    _require((status is None) != caps.device, "a plant with a device reports its link, and only then")
    _require(isinstance(plant.calibrated, bool), "calibrated is a bool")
    plant.heartbeat()
    plant.rebaseline()
    theta = plant.true_parameters()
    _require(theta is None or np.shape(theta) == (8,), "true_parameters is None or the 8 parameters a")
    _require((theta is not None) == caps.simulated_patient, "the true parameters are known exactly for a simulation")

    def run() -> list[PlantState]:
        if caps.simulated_patient:
            plant.reset(q0)
        states = [plant.read()]
        for k in range(ticks):
            plant.apply(np.array([2.0 * math.sin(0.1 * k), -1.0]))
            states.append(plant.read())
        return states

    states = run()
    for st in states:
        _require(isinstance(st, PlantState), "read() must return a PlantState")
        _require(st.q.shape == (2,) and st.tau_measured.shape == (2,), "q and tau_measured have shape (2,)")
        _require(np.all(np.isfinite(st.q)) and math.isfinite(st.t), "state values are finite")
        _require(np.all(np.abs(st.q) < 4 * math.pi), "angles are in radians")
    dts = np.diff([s.t for s in states])
    _require(np.all(dts > 0), "timestamps increase")
    _require(abs(float(np.median(dts)) - plant.period) < 0.5 * plant.period, "one period per command")
    plant.apply(np.zeros(2))
    if caps.simulated_patient:
        again = run()
        for a, b in zip(states, again):
            _require(a.t == b.t and np.array_equal(a.q, b.q), "a reset and the same commands reproduce the run")
    plant.close()
    plant.close()
    try:
        plant.apply(np.zeros(2))
    except (RuntimeError, OSError):
        pass
    else:
        raise AssertionError("apply() after close() must raise")
