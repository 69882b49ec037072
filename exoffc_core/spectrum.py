"""Power of a sampled signal above a frequency: how the knee's fast motion (issue 15's ripple) is measured.

The signal, less its mean, is weighted by a Hann window, and the squared magnitudes of its discrete Fourier transform
are summed over the bins above the frequency: [signal unit² summed over bins], a figure to compare between runs
of the same length and rate, with its share of all the power above DC beside it.
"""

from __future__ import annotations

import numpy as np


def power_above(x: np.ndarray, dt: float, hz: float) -> tuple[float, float]:
    """(power above ``hz`` [Hz], its share of the power above DC; NaN for a constant signal) of ``x`` sampled every
    ``dt`` [s]."""
    x = np.asarray(x, dtype=float)
    spectrum = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(len(x)))) ** 2
    freq = np.fft.rfftfreq(len(x), dt)
    above, total = float(spectrum[freq > hz].sum()), float(spectrum[1:].sum())
    return above, above / total if total > 0.0 else float("nan")  # a constant signal has no share to give
