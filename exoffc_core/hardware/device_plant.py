"""``DevicePlant``: what the control loop needs of a hardware plant beyond the ``Plant`` contract.

A hardware plant (``hardware_link.HardwareLink``, or a test stand-in) also carries the device's
enable and stop requests, the time of its last valid state (the supervisor's watchdog) and what
the device says of itself. The loop drives any plant with ``is_simulated = False`` through these
alone; it never asks which plant it has.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

from exoffc_core.plant import Plant


@runtime_checkable
class DevicePlant(Plant, Protocol):
    """A ``Plant`` in front of real actuators.

    Its ``read()`` state may carry ``device_stop`` and ``device_fault`` (bool) from the device's
    status and fault bits; the loop treats a missing attribute as False.
    """

    enable: bool
    """Torque output wanted: the loop sets it from the supervisor's arming, every tick."""
    stop: bool
    """Stop request sent to the device, from STOP until an operator's reset."""
    calibrated: bool
    """The device's encoders are referenced (the loop refuses to arm otherwise)."""
    last_valid_time: float | None
    """Time of the last valid state on the loop clock's time base (``time.monotonic`` for the real link) [s]."""

    def stale(self, now: float | None = None) -> bool:
        """True when no valid state came within the host watchdog time."""

    def rebaseline(self) -> None:
        """After an operator's reset: take the next frame as the new baseline of the link's checks."""

    def check_limits(self, q_min: Sequence[float], q_max: Sequence[float], torque_limit: Sequence[float]) -> str:
        """ "" when these host limits [rad, N·m] lie inside the device's, else why not."""

    def link_status(self) -> dict:
        """JSON-friendly state of the link for a dashboard."""
