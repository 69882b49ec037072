"""The reference's knee against the normative mean ± 1 SD (issue 15: "report the reference knee angle against the
normative mean ± 1 SD"; ``model.reference_knee``, docs/path.md §The knee against the normative)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoffc_core.model.gait_data import SPEED_GROUPS
from exoffc_core.model.gait_path import WHOLE_STEP
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.model.reference_knee import knee_against_normative, point_at_phase

L1, L2 = 0.494, 0.405


@pytest.fixture(scope="module")
def knees():
    return {(ref, g): knee_against_normative(build_path(PathChoice(reference=ref, speed_group=g), L1, L2), g)
            for ref in ("whole_step", "rounded") for g in SPEED_GROUPS}  # fmt: skip


def test_the_point_is_the_path_s_own_at_that_phase_and_its_knee_is_the_law_of_cosines():
    """Independent checks: the global projection of the point found gives back the phase asked for, and the knee
    from the foot's distance to the hip, cos q2 = (|P|² − l1² − l2²) / (2 l1 l2), is the one reported."""
    path = build_path(PathChoice(reference="whole_step"), L1, L2)
    report = knee_against_normative(path)
    for pct, knee_deg in zip(report.cycle_pct, report.reference_deg):
        point = point_at_phase(path, pct / 100.0)
        back = path.project(point)
        assert np.linalg.norm(back.point - point) < 1e-7
        assert abs((back.phase - pct / 100.0 + 0.5) % 1.0 - 0.5) < 1e-6, pct
        r2 = float(point @ point)
        assert math.degrees(math.acos((r2 - L1**2 - L2**2) / (2 * L1 * L2))) == pytest.approx(knee_deg, abs=1e-6)
    assert len(report.cycle_pct) == 50 and report.cycle_pct[-1] == 98.0


def test_the_whole_step_s_knee_leaves_the_normative_band_at_heel_strike_and_at_its_floor_only(knees):
    """Free, whole step: 13 of 50 knots outside the mean ± 1 SD, all about heel strike (88–2 %: the turn that keeps
    late swing 10 mm from early stance, near full extension where 1 mm of foot is 3° of knee) or in mid-stance
    (36–44 %: the 13° knee floor, where the normative knee is straighter). Largest: +3.0 SD at 96 % (24° against
    4.6 ± 6.6°); at initial contact 16.7° against 5.6 ± 5.7°."""
    report = knees[("whole_step", "Free")]
    outside = report.outside_one_sd
    assert len(outside) == 13, outside
    assert all(p >= 88.0 or p <= 2.0 or 36.0 <= p <= 44.0 for p in outside), outside
    floor_deg = math.degrees(WHOLE_STEP.knee_floor)
    stance = (report.cycle_pct >= 36.0) & (report.cycle_pct <= 44.0)
    assert np.all(report.reference_deg[stance] >= floor_deg), report.reference_deg[stance]
    assert np.all(report.reference_deg[stance] <= floor_deg + 3.0), report.reference_deg[stance]  # at the floor
    assert np.all(report.reference_deg[stance] > report.mean_deg[stance] + report.sd_deg[stance])
    z, at = report.largest
    assert 2.8 < z < 3.2 and at == 96.0
    assert 16.0 < report.reference_deg[0] < 17.5


def test_the_whole_step_keeps_the_knee_closer_to_the_normative_than_the_rounded_reference_in_every_group(knees):
    """Outside ± 1 SD, whole step against rounded (of 50 knots): Very Slow 8/13, Slow 8/15, Free 13/16, Fast 13/16,
    Very Fast 14/21; and the largest departure is smaller in every group."""
    for group in SPEED_GROUPS:
        whole, rounded = knees[("whole_step", group)], knees[("rounded", group)]
        assert len(whole.outside_one_sd) < len(rounded.outside_one_sd), group
        assert abs(whole.largest[0]) < abs(rounded.largest[0]), group
