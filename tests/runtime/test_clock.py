"""The loop's clocks: the wall clock never returns before a deadline, spinning or not; the fake one jumps."""

from __future__ import annotations

import pytest

from exoffc_core.runtime.clock import FakeClock, MonotonicClock


@pytest.mark.parametrize("spin", [0.0, 0.0002])
def test_the_wall_clock_returns_at_or_after_each_deadline(spin):
    clock = MonotonicClock(spin=spin)
    t = clock.now()
    for _ in range(20):
        t += 0.001
        clock.sleep_until(t)
        assert clock.now() >= t
    clock.sleep_until(t - 1.0)  # a deadline already past: returns at once
    assert clock.now() >= t


def test_the_wall_clock_sleeps_by_default_and_refuses_a_spin_out_of_range():
    assert MonotonicClock().spin == 0.0
    for bad in (-1e-4, 0.01, float("nan")):
        with pytest.raises(ValueError, match="spin"):
            MonotonicClock(spin=bad)


def test_the_fake_clock_jumps_to_each_deadline_and_never_back():
    clock = FakeClock(2.0)
    clock.sleep_until(2.5)
    assert clock.now() == 2.5
    clock.sleep_until(1.0)
    assert clock.now() == 2.5
