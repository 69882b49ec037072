"""The pure packing of one tick (``runtime.tick_row``): σ unwrapping across the path's end, the flag bits."""

from __future__ import annotations

import pytest

from exoffc_core.runtime.telemetry import (
    FLAG_DISARMED,
    FLAG_FAULT,
    FLAG_FROZEN,
    FLAG_PAUSED,
    FLAG_PUSHING,
    FLAG_RAMPING,
    FLAG_SATURATED,
    FLAG_STOP,
)
from exoffc_core.runtime.tick_row import tick_flags, unwrap

L = 1.42


@pytest.mark.parametrize(
    ("previous", "s", "step"),
    [(0.30, 0.31, 0.01), (L - 0.01, 0.01, 0.02), (0.01, L - 0.01, -0.02), (0.5, 0.5, 0.0)],
)
def test_sigma_keeps_counting_across_the_end_of_the_path(previous, s, step):
    """Crossing σ = L forwards adds the short way round, never −L (and backwards subtracts it)."""
    assert unwrap(10.0, previous, s, L) == pytest.approx(10.0 + step, abs=1e-12)


def test_a_whole_cycle_of_small_steps_adds_one_path_length():
    total, previous = 0.0, 0.0
    for k in range(1, 1001):
        s = (k * L / 1000) % L
        total, previous = unwrap(total, previous, s, L), s
    assert total == pytest.approx(L, rel=1e-9)


def test_each_condition_sets_its_own_flag_and_only_it():
    off = {"paused": False, "frozen": False, "saturated": False, "faulted": False, "pushing": False,
           "stop": False, "armed": True, "ramping": False}  # fmt: skip
    assert tick_flags(**off) == 0
    for name, bit in (("paused", FLAG_PAUSED), ("frozen", FLAG_FROZEN), ("saturated", FLAG_SATURATED),
                      ("faulted", FLAG_FAULT), ("pushing", FLAG_PUSHING), ("stop", FLAG_STOP),
                      ("ramping", FLAG_RAMPING)):  # fmt: skip
        assert tick_flags(**{**off, name: True}) == bit, name
    assert tick_flags(**{**off, "armed": False}) == FLAG_DISARMED
    bits = [FLAG_PAUSED, FLAG_FROZEN, FLAG_SATURATED, FLAG_FAULT, FLAG_PUSHING, FLAG_STOP, FLAG_RAMPING, FLAG_DISARMED]
    assert len(set(bits)) == len(bits) and all(b & (b - 1) == 0 for b in bits), "distinct single bits"
