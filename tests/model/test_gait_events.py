"""The shipped normative gait events (Schwartz 2008, "Cycle Events"): complete, and consistent with each other."""

from __future__ import annotations

import pytest

from exoffc_core.model.gait_data import FOOT_OFF, SPEED_GROUPS, gait_events


def test_every_event_for_every_speed_group_with_an_sd():
    events = gait_events()
    assert set(events) == {"opposite_foot_off", "opposite_foot_contact", "ipsilateral_foot_off", "double_support"}
    for name, groups in events.items():
        assert tuple(groups) == SPEED_GROUPS, name
        assert all(0.0 < mean < 1.0 and 0.0 < sd < 0.2 for mean, sd in groups.values()), name
    assert FOOT_OFF == {g: m for g, (m, _) in events["ipsilateral_foot_off"].items()}


def test_double_support_is_the_two_stretches_both_feet_are_down():
    """Double support = (opposite foot off − 0) + (ipsilateral foot off − opposite foot contact), in every group: the
    file's four events agree with each other as a gait cycle's events must."""
    e = gait_events()
    for g in SPEED_GROUPS:
        ds = e["opposite_foot_off"][g][0] + e["ipsilateral_foot_off"][g][0] - e["opposite_foot_contact"][g][0]
        assert ds == pytest.approx(e["double_support"][g][0], abs=0.005), g


def test_stance_shortens_as_walking_gets_faster():
    shares = [FOOT_OFF[g] for g in SPEED_GROUPS]
    assert shares == sorted(shares, reverse=True) and shares[0] - shares[-1] > 0.1
