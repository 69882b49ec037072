"""The one rule for a schedule that moves the assistance by itself (progressive assistance, catch cycles) on hardware.

In simulation such a schedule runs whenever the holder starts it. Against real hardware it runs only when its
settings (the preset's) say ``on_hardware``, and while it runs, new settings must keep saying so: a schedule
cannot be started, nor left running, on a patient's leg by settings written for the simulated one.
"""

from __future__ import annotations

from typing import Protocol

from exoffc_core.plant import PlantCapabilities


class ScheduleSettings(Protocol):
    """What the rule reads of a schedule's settings (``ProgressionSettings``, ``CatchSettings``)."""

    @property
    def on_hardware(self) -> bool: ...


def refusal(
    plant: PlantCapabilities, what: str, settings: ScheduleSettings, *, starting: bool, running: bool
) -> str | None:
    """Why ``settings`` may not drive the schedule named ``what`` on a plant of these capabilities (None: they may).

    ``starting``: the settings start it; otherwise they replace the settings of a schedule that runs when
    ``running`` (a schedule that is off takes new settings freely: they are checked when it starts)."""
    if plant.simulated_patient or settings.on_hardware:
        return None
    if starting:
        return f"{what} on hardware needs on_hardware in its settings (the preset's)"
    if running:
        return f"{what} runs on hardware: the new settings must keep on_hardware"
    return None
