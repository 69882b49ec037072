"""The tick's q̇ (``runtime.joint_velocity``): the device's own when it has one, else the estimator, NaN across gaps."""

from __future__ import annotations

import numpy as np

from exoffc_core.control.velocity import VelocityEstimator
from exoffc_core.runtime.joint_velocity import JointVelocity

T = 0.001


def test_without_a_device_q_dot_is_the_estimator_on_q():
    jv, ref = JointVelocity(T, 200.0), VelocityEstimator(T, 200.0)
    for k in range(50):
        q = np.array([0.5 * k * T, -0.2 * k * T])
        np.testing.assert_array_equal(jv.update(q, None), ref.update(q))
    assert jv.cutoff_hz == 200.0


def test_a_device_q_dot_is_taken_as_it_is():
    jv = JointVelocity(T, 200.0)
    jv.update(np.zeros(2), None)
    np.testing.assert_array_equal(jv.update(np.array([5.0, 5.0]), np.array([0.1, -0.3])), [0.1, -0.3])


def test_non_finite_q_gives_nan_and_the_estimate_restarts_after_the_gap():
    """No derivative across a gap: the first rate after it is zero (a restart), not (q_after − q_before)/T."""
    jv = JointVelocity(T, 200.0)
    for k in range(20):
        jv.update(np.array([1.0 * k * T, 0.0]), None)
    assert np.all(np.isnan(jv.update(np.array([np.nan, 0.3]), None)))
    after = jv.update(np.array([2.0, 0.3]), None)
    np.testing.assert_array_equal(after, [0.0, 0.0])
    moving = jv.update(np.array([2.0 + 0.5 * T, 0.3]), None)
    assert 0.0 < moving[0] < 0.5
