"""Where the knee's fast motion comes from (issue 15's ripple; docs/path.md §What the knee's reference contains).

The knee's power above 4 Hz is measured over 4 cycles at 42 steps/min (``spectrum.power_above``, 1 kHz). The
normative knee played at its own timing has almost none, and so does the raw normative foot path walked exactly at
its own speed profile: the path, its phase and its profile add nothing. The whole-step reference walked exactly has
about a hundred times more, nearly all of it about heel strike, where the regularization the issue asks for (late
swing kept 10 mm from early stance, the knee floor of 13°) moves the foot a few millimetres near full extension,
where a millimetre of foot is 3° of knee. That is more than a tenth of the constant-speed form's figure in the loop
(4.4×10³), so a tenth of it (issue 15's acceptance) is out of reach for the whole step by its own reference.
"""

from __future__ import annotations

import numpy as np
import pytest

from exoffc_core.model import gait_data
from exoffc_core.model.gait_path import WHOLE_STEP, GaitPath
from exoffc_core.model.kinematics import inverse_kinematics
from exoffc_core.model.path_geometry import (
    ARC_SAMPLES,
    DENSE_SAMPLES,
    foot_curve,
    periodic_angles,
    resample_by_arc_length,
)
from exoffc_core.model.reference_walk import walk
from exoffc_core.model.speed_profile import SpeedProfileSettings
from exoffc_core.spectrum import power_above

L1, L2 = 0.494, 0.405
CADENCE = 42.0 / 120.0
SECONDS = 4.0 / CADENCE
DT = 1e-3


def _walked_knee(path: GaitPath) -> tuple[np.ndarray, np.ndarray]:
    """The knee [rad] of the foot walked exactly on ``path`` for 4 cycles, and the gait phase at each sample."""
    sigma = walk(path, CADENCE, SECONDS, DT) % path.length
    q = inverse_kinematics(L1, L2, np.array([path.point(s) for s in sigma]))
    return q[:, 1], np.array([path.gait_phase(s) for s in sigma])


def test_the_normative_knee_at_its_own_timing_and_the_raw_path_walked_exactly_have_almost_none():
    angles = gait_data.normative_angles("Free")
    t = np.arange(round(SECONDS / DT)) * DT
    _, knee = periodic_angles(angles, (t * CADENCE) % 1.0)
    normative, share = power_above(knee, DT, 4.0)
    assert normative < 10.0 and share < 1e-5, (normative, share)  # measured 3.7 (1.6e-6 of the total)
    # The raw foot path (no floor, no turn), its phase and a profile floored at 2 % of its mean: the same.
    phase = np.arange(DENSE_SAMPLES) / DENSE_SAMPLES
    thigh, knee_dense = periodic_angles(angles, phase)
    pts, ph, _ = resample_by_arc_length(foot_curve(L1, L2, thigh, knee_dense), phase, ARC_SAMPLES)
    raw = GaitPath(pts, ph, L1, L2, "raw", None, SpeedProfileSettings(floor_fraction=0.02, smoothing=0.0))
    walked, _ = power_above(_walked_knee(raw)[0], DT, 4.0)
    assert walked < 10.0, walked  # measured 5.3


def test_the_whole_step_s_own_reference_has_a_hundred_times_more_nearly_all_about_heel_strike():
    knee, phase = _walked_knee(GaitPath.normative(regularization=WHOLE_STEP))
    power, _ = power_above(knee, DT, 4.0)
    assert 300.0 < power < 700.0, power  # measured 484: above a tenth of the constant form's 4.4e3 in the loop
    # The fast part of the knee (above 4 Hz, by the transform), and where in the cycle its energy lies.
    spectrum = np.fft.rfft(knee - knee.mean())
    spectrum[np.fft.rfftfreq(len(knee), DT) <= 4.0] = 0.0
    fast = np.fft.irfft(spectrum, len(knee))
    about_heel_strike = (phase >= 0.85) | (phase < 0.05)
    share = float(np.sum(fast[about_heel_strike] ** 2) / np.sum(fast**2))
    assert share > 0.7, share  # measured 0.8, in a fifth of the cycle
    assert np.degrees(np.max(np.abs(fast))) == pytest.approx(1.2, abs=0.3)  # [deg] at its largest
