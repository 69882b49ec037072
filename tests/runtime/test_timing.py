"""The loop's wall-clock figures (``runtime.timing``): tick spacing and the achieved speed."""

from __future__ import annotations

import math

import pytest

from exoffc_core.runtime.timing import LoopTiming


def test_the_period_is_the_wall_time_since_the_previous_tick():
    timing = LoopTiming()
    assert math.isnan(timing.tick(10.0, 0.0))
    assert timing.tick(10.0015, 0.001) == pytest.approx(0.0015)


def test_the_achieved_speed_is_plant_time_over_wall_time_over_a_second_or_more():
    """Plant time advancing 2 ms per 1 ms of wall clock: speed 2, known once a second of wall time has passed."""
    timing = LoopTiming()
    for k in range(1000):
        timing.tick(5.0 + k * 0.001, k * 0.002)
    assert math.isnan(timing.achieved_speed), "not a whole second yet"
    timing.tick(6.0005, 2.001)
    assert timing.achieved_speed == pytest.approx(2.001 / 1.0005)
    for k in range(1, 1001):
        timing.tick(6.0005 + k * 0.001, 2.001 + k * 0.0005)  # slowed to half speed
    timing.tick(7.001, 2.50125)
    assert timing.achieved_speed == pytest.approx(0.5, rel=1e-3)
