"""Velocity estimation from encoder positions: error bound, delay, wrap-around, validation, reset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoffc_core import ExoffcError, InvalidParameter
from exoffc_core.control.velocity import VelocityEstimator

T = 1e-3
"""Sample period [s] of the loop (1 kHz)."""
COMPONENTS = [  # (joint, amplitude [rad], frequency [Hz], phase [rad]): sinusoids in the 0.5–2 Hz gait band
    (0, 0.6, 0.5, 0.3),
    (0, 0.3, 2.0, 1.1),
    (1, 0.5, 1.0, 1.0),
    (1, 0.2, 1.7, 0.2),
]
OFFSET = np.array([math.pi - 0.1234, 0.6543])
"""Offsets off the encoder grid, so the quantization error is not artificially zero at t = 0."""
TRANSIENT = 0.05
"""[s] skipped at the start: the estimate starts from rest; the start error decays as p^k, p = 1 − α
(≤ 0.9 even at 20 Hz)."""


def trajectory(duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """t [s], q [rad], q̇ [rad/s], q̈ [rad/s²] of the known smooth trajectory, shapes (n,), (n, 2) ×3."""
    t = np.arange(round(duration / T)) * T
    q = np.tile(OFFSET, (len(t), 1))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    for j, A, f, ph in COMPONENTS:
        w = 2 * math.pi * f
        q[:, j] += A * np.sin(w * t + ph)
        qd[:, j] += A * w * np.cos(w * t + ph)
        qdd[:, j] -= A * w * w * np.sin(w * t + ph)
    return t, q, qd, qdd


def quantize(q: np.ndarray, counts: int) -> np.ndarray:
    res = 2 * math.pi / counts
    return np.round(q / res) * res


def run(est: VelocityEstimator, q: np.ndarray) -> np.ndarray:
    return np.array([est.update(x) for x in q])


@pytest.mark.parametrize("counts", [2**14, 2**16])
def test_rms_error_against_quantized_input_is_within_the_filter_bound(counts):
    r"""Error bound from the filter (backward difference, then y_k = y_{k−1} + α (u_k − y_{k−1}), p = 1 − α).

    Two independent parts:

    * Lag. At gait frequencies (ωδ ≈ 0.02) the estimate is q̇(t − δ) with δ = τ_f + T/2, so the
      error is q̇(t) − q̇(t − δ) ≈ δ q̈(t): RMS δ·rms(q̈), and at most δ·max|q̈|.
    * Quantization. The encoder error e_k is within ±res/2 and, for a signal moving several counts
      per sample, close to white with variance res²/12. The estimate sees Σ g_j e_{k−j} / T with
      g = h * (1 − z⁻¹), h_j = α p^j: g_0 = α, g_j = −α² p^{j−1}. Hence
        white: σ² = (res/T)²/12 · Σ g_j² = (res/T)²/12 · 2α²/(2 − α)
        worst: |n_k| ≤ (res/2T) Σ |g_j| = (res/2T) · 2α = α res / T   (holds for any e_k).
    RMS ≤ 1.15 · sqrt(σ² + (δ rms q̈)²) (15 % for the non-white stretches near turning points),
    max ≤ α res/T + 1.02 δ max|q̈| (2 % for the O((ωδ)²) terms the delay model leaves out).
    """
    t, q, qd, qdd = trajectory(6.0)
    est = VelocityEstimator(T)
    out = run(est, quantize(q, counts))
    keep = t > TRANSIENT
    err = out[keep] - qd[keep]
    res, a, delay = 2 * math.pi / counts, est.alpha, est.delay
    assert a == pytest.approx(T / (T + 1 / (2 * math.pi * 200.0)))
    sigma_q = (res / T) * a / math.sqrt(6 * (2 - a))
    sigma_lag = delay * np.sqrt(np.mean(qdd[keep] ** 2, axis=0))
    rms = np.sqrt(np.mean(err**2, axis=0))
    assert np.all(rms < 1.15 * np.sqrt(sigma_q**2 + sigma_lag**2)), (rms, sigma_q, sigma_lag)
    worst = a * res / T + 1.02 * delay * np.max(np.abs(qdd[keep]), axis=0)
    assert np.all(np.max(np.abs(err), axis=0) < worst)
    # The bound is not vacuous: the quantization part is there (finer encoder, smaller error).
    assert np.all(rms > sigma_lag)


def test_finer_encoder_gives_smaller_error():
    t, q, qd, _ = trajectory(4.0)
    keep = t > TRANSIENT
    rms = [
        np.sqrt(np.mean((run(VelocityEstimator(T), quantize(q, c))[keep] - qd[keep]) ** 2))
        for c in (2**12, 2**14, 2**16)
    ]
    assert rms[0] > rms[1] > rms[2]


@pytest.mark.parametrize("counts", [None, 2**14, 2**16])
def test_delay_on_sinusoids_is_tau_f_plus_half_a_period(counts):
    """Lag fitted by least squares: q̇ − q̇_est ≈ δ q̈ (the cross-correlation of the error with q̈)."""
    t, q, qd, qdd = trajectory(6.0)
    est = VelocityEstimator(T)
    out = run(est, q if counts is None else quantize(q, counts))
    keep = t > TRANSIENT
    expected = 1 / (2 * math.pi * 200.0) + T / 2
    assert est.delay == pytest.approx(expected, rel=1e-12)
    for j in range(2):
        r, a = qd[keep, j] - out[keep, j], qdd[keep, j]
        lag = float(r @ a / (a @ a))
        assert lag == pytest.approx(expected, rel=0.02), (j, lag)


@pytest.mark.parametrize("cutoff_hz", [20.0, 50.0, 200.0])
def test_ramp_response(cutoff_hz):
    """q = w t from rest: the estimate converges to w exactly; it reaches 63 % about τ_f + T/2 after the step.

    The backward difference sees the velocity step at t = 0 as a step of its input at k = 1 (centred
    T/2 late); the filter then gives y_k = w (1 − p^k), 63 % at k = 1/ln(1 + T/τ_f) ≈ τ_f/T + 1/2.
    """
    w = np.array([1.7, -0.9])
    est = VelocityEstimator(T, cutoff_hz)
    tau_f = 1 / (2 * math.pi * cutoff_hz)
    pre = [est.update(np.array([0.3, 0.5])) for _ in range(5)]  # at rest before the ramp
    assert np.all(np.array(pre) == 0.0)
    k = np.arange(0, 400)
    y = np.array([est.update(np.array([0.3, 0.5]) + w * kk * T) for kk in k])
    np.testing.assert_allclose(y[-1], w, rtol=1e-9)
    frac = y[:, 0] / w[0]
    assert np.all(np.diff(frac) > -1e-9) and frac[0] == 0.0  # monotone rise, no overshoot
    i = int(np.argmax(frac >= 1 - math.exp(-1)))
    t63 = ((i - 1) + (1 - math.exp(-1) - frac[i - 1]) / (frac[i] - frac[i - 1])) * T
    assert t63 == pytest.approx(tau_f + T / 2, abs=0.15 * T)
    np.testing.assert_allclose(y[:, 1] / w[1], frac, rtol=1e-9)


@pytest.mark.parametrize("wrap", ["pm_pi", "zero_2pi"])
@pytest.mark.parametrize("counts", [None, 2**14])
def test_q1_wrap_around_gives_no_spike(wrap, counts):
    """q1 reported wrapped, (−π, π] or [0, 2π), crossing the cut many times: same estimate as unwrapped."""
    t = np.arange(3000) * T
    centre = math.pi if wrap == "pm_pi" else 0.0
    q = np.stack([centre + 0.8 * np.sin(2 * math.pi * t), 0.6 + 0.3 * np.sin(2 * math.pi * 1.5 * t)], axis=1)
    if counts is not None:
        q = quantize(q, counts)
    wrapped = q.copy()
    wrapped[:, 0] = np.angle(np.exp(1j * q[:, 0])) if wrap == "pm_pi" else np.mod(q[:, 0], 2 * math.pi)
    assert np.any(np.abs(np.diff(wrapped[:, 0])) > math.pi)  # the cut is really crossed
    ref = run(VelocityEstimator(T), q)
    got = run(VelocityEstimator(T), wrapped)
    np.testing.assert_allclose(got, ref, atol=1e-6)
    res = 0.0 if counts is None else 2 * math.pi / counts
    assert np.max(np.abs(got[:, 0])) < 0.8 * 2 * math.pi + 2 * res / T


@pytest.mark.parametrize("period", [0.0, -1e-3, math.nan, math.inf])
def test_invalid_period_raises(period):
    with pytest.raises(InvalidParameter, match="period"):
        VelocityEstimator(period)


@pytest.mark.parametrize("cutoff_hz", [500.0, 800.0, 0.0, -10.0, math.nan, math.inf])
def test_invalid_cutoff_raises(cutoff_hz):
    """At T = 1 ms the Nyquist frequency is 500 Hz: the cutoff must lie strictly inside (0, 500) Hz."""
    with pytest.raises(InvalidParameter, match="cutoff_hz") as exc:
        VelocityEstimator(T, cutoff_hz)
    assert isinstance(exc.value, ExoffcError) and "500" in str(exc.value)


def test_cutoff_just_below_nyquist_is_accepted():
    assert VelocityEstimator(T, 499.0).cutoff_hz == 499.0


def test_reset_forgets_the_past():
    _, q, _, _ = trajectory(1.0)
    est = VelocityEstimator(T)
    moving = run(est, q)
    assert np.max(np.abs(moving[-1])) > 0.1
    est.reset()
    # A far jump after reset is not differenced against the old sample.
    first = est.update(q[0] + np.array([1.0, -0.5]))
    np.testing.assert_array_equal(first, np.zeros(2))
    fresh = VelocityEstimator(T)
    fresh.update(q[0] + np.array([1.0, -0.5]))
    np.testing.assert_array_equal(run(est, q[:200]), run(fresh, q[:200]))


def test_reset_to_a_state():
    _, q, qd, qdd = trajectory(1.0)
    est = VelocityEstimator(T)
    run(est, q[::-1])
    est.reset(q[100], qd[100])
    fresh = VelocityEstimator(T)
    fresh.reset(q[100], qd[100])
    np.testing.assert_array_equal(run(est, q[101:300]), run(fresh, q[101:300]))
    # Started at the true rate there is no start-up transient: the error never exceeds the lag δ·|q̈|.
    again = VelocityEstimator(T)
    again.reset(q[100], qd[100])
    out = run(again, q[101:120])
    assert np.max(np.abs(out - qd[101:120])) < 1.05 * again.delay * np.max(np.abs(qdd[100:120]))
