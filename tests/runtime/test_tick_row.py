"""σ unwrapped across the path's end (``runtime.tick_row.ArcLengthUnwrap``, the compiled tick's
``path_kernels.unwrap_phase``)."""

from __future__ import annotations

import pytest

from exoffc_core.runtime.tick_row import ArcLengthUnwrap

L = 1.42


@pytest.mark.parametrize(
    ("previous", "s", "step"),
    [(0.30, 0.31, 0.01), (L - 0.01, 0.01, 0.02), (0.01, L - 0.01, -0.02), (0.5, 0.5, 0.0)],
)
def test_sigma_keeps_counting_across_the_end_of_the_path(previous, s, step):
    """Crossing σ = L forwards adds the short way round, never −L (and backwards subtracts it)."""
    u = ArcLengthUnwrap()
    u.update(10.0 + previous, L)  # a total of 10 + previous held, previous σ wrapped below
    u.state[0], u.state[1] = 10.0, previous
    assert u.update(s, L) == pytest.approx(10.0 + step, abs=1e-12)


def test_a_whole_cycle_of_small_steps_adds_one_path_length():
    u = ArcLengthUnwrap()
    assert u.total is None
    u.update(0.0, L)
    for k in range(1, 1001):
        total = u.update((k * L / 1000) % L, L)
    assert total == pytest.approx(L, rel=1e-9)
    u.restart()
    assert u.total is None and u.update(0.7, L) == 0.7, "after a restart the count starts at σ itself"
