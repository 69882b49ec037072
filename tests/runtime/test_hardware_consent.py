"""The one rule for schedules that move the assistance by themselves on hardware (progression, catch cycles)."""

from __future__ import annotations

import pytest

from exoffc_core.control.progression import ProgressionSettings
from exoffc_core.plant import PlantCapabilities
from exoffc_core.runtime import catch_loop, hardware_consent, progression_loop
from exoffc_core.runtime.catch_cycles import CatchSettings

SIMULATED = PlantCapabilities(simulated_patient=True, ticks_are_time=True, device=False)
HARDWARE = PlantCapabilities(simulated_patient=False, ticks_are_time=False, device=True)


@pytest.mark.parametrize("settings", [ProgressionSettings(), CatchSettings()], ids=["progression", "catch"])
def test_simulation_takes_any_settings_hardware_only_those_that_allow_it(settings) -> None:
    allowed = settings.model_copy(update={"on_hardware": True})
    for starting, running in ((True, False), (False, True), (False, False)):
        assert hardware_consent.refusal(SIMULATED, "x", settings, starting=starting, running=running) is None
        assert hardware_consent.refusal(HARDWARE, "x", allowed, starting=starting, running=running) is None
    started = hardware_consent.refusal(HARDWARE, "the schedule", settings, starting=True, running=False)
    assert started is not None and started.startswith("the schedule on hardware") and "on_hardware" in started
    replaced = hardware_consent.refusal(HARDWARE, "the schedule", settings, starting=False, running=True)
    assert replaced is not None and "must keep on_hardware" in replaced
    # Settings for a schedule that is off are checked when it starts, not when they are stored.
    assert hardware_consent.refusal(HARDWARE, "the schedule", settings, starting=False, running=False) is None


def test_both_schedules_name_themselves_in_the_refusal() -> None:
    assert progression_loop.WHAT == "progressive assistance" and catch_loop.WHAT == "catch cycles"
