"""The plant contract and the conformance check every plant must pass.

Data flows one way: ``read()`` gives the sensors, the loop computes a torque, ``apply(tau)``
sends it. For the simulated leg, ``apply`` also advances the simulation by one control period
(the plant's clock is simulated time); a hardware plant's clock is the device's timestamp.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol, runtime_checkable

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

    def __post_init__(self) -> None:
        for name in ("q", "tau_measured", "q_true", "qd_true", "tau_patient"):
            v = getattr(self, name)
            if v is not None:
                v.setflags(write=False)  # a reading is a fact: nobody downstream edits it


@runtime_checkable
class Plant(Protocol):
    """A hip-knee leg the loop can drive: simulated (``SimulatedLeg``) or hardware."""

    is_simulated: bool
    period: float
    """Control period the plant expects [s]."""

    def reset(self, q: np.ndarray) -> None:
        """Put the leg at rest at q [rad] (hardware: refuse or ignore)."""

    def read(self) -> PlantState:
        """The latest sensor state."""

    def apply(self, tau: np.ndarray) -> None:
        """Command joint torques [N·m], shape (2,), held until the next call."""

    def close(self) -> None:
        """Command zero torque and free every resource (idempotent)."""


def _require(condition: object, rule: str) -> None:
    # Explicit, not ``assert``: the check must hold under ``python -O`` too.
    if not condition:
        raise AssertionError(f"plant contract: {rule}")


def check_plant(plant: Plant, q0: np.ndarray | None = None, ticks: int = 50) -> None:
    """Conformance check any plant must pass (raises AssertionError naming the failed rule).

    Shapes and units of the state; timestamps increase by about one period per applied command;
    zero torque is accepted; for a simulated plant, a reset and the same commands reproduce the
    same states exactly (determinism); ``close`` is idempotent and leaves the plant unusable.
    """
    _require(isinstance(plant, Plant), "the plant does not implement the Plant protocol")
    _require(plant.period > 0 and math.isfinite(plant.period), "period must be a positive time [s]")
    q0 = np.radians([175.0, 20.0]) if q0 is None else q0

    def run() -> list[PlantState]:
        if plant.is_simulated:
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
    if plant.is_simulated:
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
