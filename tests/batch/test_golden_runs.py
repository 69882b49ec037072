"""The loops still compute what they computed when the golden runs were recorded (``golden.py``).

Integers (fault bits, latched faults, saturated ticks) must be equal; floats within ``RTOL`` of the
array's own scale. Code that reorders floating-point operations (a compiled kernel) moves a 1 s
closed-loop run by ~1e-12 of its scale; a change of the law by one part in a million of one gain
moves it by far more than ``RTOL`` (the negative control below).
"""

from __future__ import annotations

import numpy as np
import pytest
from golden import RUNS, load, run_sampled_golden

RTOL = 1e-9
"""Of max(1, max |golden|) per array."""


def assert_matches_golden(name: str, got: dict[str, np.ndarray]) -> float:
    """Every array of run ``name`` as recorded; returns the worst deviation relative to its array's scale."""
    golden = load(name)
    assert sorted(got) == sorted(golden), f"{name}: the arrays recorded"
    worst = 0.0
    for key, ref in golden.items():
        value = np.asarray(got[key])
        assert value.shape == ref.shape, f"{name}.{key}: shape {value.shape} against {ref.shape}"
        if ref.dtype.kind in "iub":
            np.testing.assert_array_equal(value, ref, err_msg=f"{name}.{key}")
            continue
        np.testing.assert_array_equal(np.isnan(value), np.isnan(ref), err_msg=f"{name}.{key}: NaN pattern")
        finite = np.isfinite(ref)
        if not finite.any():
            continue
        scale = max(1.0, float(np.max(np.abs(ref[finite]))))
        deviation = float(np.max(np.abs(value[finite] - ref[finite]))) / scale
        assert deviation <= RTOL, f"{name}.{key}: {deviation:.3g} of its scale {scale:.3g} from the golden run"
        worst = max(worst, deviation)
    return worst


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=[] if n == "sampled" else [pytest.mark.slow]) for n in RUNS]
)  # fmt: skip
def test_the_loop_computes_its_golden_run(name: str) -> None:
    worst = assert_matches_golden(name, RUNS[name]())
    print(f"\n{name}: worst deviation {worst:.3g} of scale")


def test_a_change_of_one_gain_by_a_millionth_fails_the_golden_comparison() -> None:
    """The negative control: the sampled run with K_ft × (1 + 1e-6) is caught."""
    from exoffc_core.control.gains import FieldGains

    default = FieldGains()
    nudged = default.replace(tangential_push=default.tangential_push * (1.0 + 1e-6))
    with pytest.raises(AssertionError, match="from the golden run"):
        assert_matches_golden("sampled", run_sampled_golden(nudged))
