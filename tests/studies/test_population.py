"""The virtual population: reproducible from its seed, distributed as specified, validated."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from exoffc_core.model.anthropometry import DE_LEVA_1996_TABLE_4
from exoffc_core.studies.population import (
    BODY_SOURCE,
    DEFAULT_BODIES,
    BodyDistribution,
    Impairment,
    PopulationSpec,
    Range,
    sample_patient,
    sample_population,
)


def test_defaults_come_from_the_cited_source_file():
    from importlib.resources import files

    text = (files("exoffc_core") / "data" / "population_source.md").read_text(encoding="utf-8")
    assert "NHANES 2017–March 2020" in BODY_SOURCE and "NHANES" in text and "4081" in text and "4221" in text
    for sex in ("male", "female"):
        b = DEFAULT_BODIES[sex]
        # every default number is written in the source note's table, as given there
        for value in (b.stature_mean, b.stature_sd, b.log_mass_mean, b.log_mass_sd, b.correlation):
            assert f"{value:g}" in text, (sex, value)


def test_patient_i_is_the_same_in_any_population_size_or_chunk():
    spec = PopulationSpec(size=50, seed=7)
    everyone = sample_population(spec)
    assert sample_population(spec, [31, 3]) == [everyone[31], everyone[3]]
    assert sample_population(spec.model_copy(update={"size": 500}), range(50)) == everyone
    again = sample_population(PopulationSpec(size=50, seed=7))
    assert again == everyone
    other = sample_population(PopulationSpec(size=50, seed=8))
    assert [p.stature for p in other] != [p.stature for p in everyone]


def _truncated_sd_factor(c: float) -> float:
    """SD of a standard normal truncated to [−c, c] (independent of the sampler)."""
    phi = math.exp(-0.5 * c * c) / math.sqrt(2 * math.pi)
    mass = math.erf(c / math.sqrt(2))
    return math.sqrt(1.0 - 2.0 * c * phi / mass)


def test_bodies_follow_the_specified_bivariate_normal():
    male = BodyDistribution(stature_mean=1.76, stature_sd=0.07, log_mass_mean=4.45, log_mass_sd=0.23, correlation=0.5)
    female = BodyDistribution(stature_mean=1.62, stature_sd=0.065, log_mass_mean=4.3, log_mass_sd=0.26, correlation=0.3)
    spec = PopulationSpec(size=6000, seed=1, female_fraction=0.4, male=male, female=female, stature_resolution=0.0)
    pats = sample_population(spec)
    women = [p for p in pats if p.sex == "female"]
    # share of women: binomial, 4 SD
    assert abs(len(women) / len(pats) - 0.4) < 4 * math.sqrt(0.4 * 0.6 / len(pats))
    for sex, dist in (("male", male), ("female", female)):
        group = [p for p in pats if p.sex == sex]
        h = np.array([p.stature for p in group])
        m = np.log([p.body_mass for p in group])
        n = len(group)
        # Truncation at ±3 SD is symmetric (mean kept) and shrinks the SD by a known factor;
        # the bivariate truncation (both |z| ≤ 3) changes it by less than 0.3 % more.
        f = _truncated_sd_factor(3.0)
        assert abs(h.mean() - dist.stature_mean) < 4 * dist.stature_sd / math.sqrt(n)
        assert abs(m.mean() - dist.log_mass_mean) < 4 * dist.log_mass_sd / math.sqrt(n)
        assert h.std() == pytest.approx(f * dist.stature_sd, rel=0.05)
        assert m.std() == pytest.approx(f * dist.log_mass_sd, rel=0.05)
        assert np.corrcoef(h, m)[0, 1] == pytest.approx(dist.correlation, abs=4 / math.sqrt(n))
        assert np.all(np.abs(h - dist.stature_mean) <= 3 * dist.stature_sd + 1e-12)


def test_legs_are_de_leva_segments_of_the_rounded_stature():
    spec = PopulationSpec(size=40, seed=3)
    for p in sample_population(spec):
        assert round(p.stature / 0.005) * 0.005 == pytest.approx(p.stature, abs=1e-12)
        table = DE_LEVA_1996_TABLE_4[p.sex]
        lp = p.model.leg_params()
        assert lp.thigh_length == pytest.approx(
            table["thigh"]["length_mm"] / table["stature_mm"] * p.stature, rel=1e-12
        )
        assert lp.shank_length == pytest.approx(
            table["shank"]["length_mm"] / table["stature_mm"] * p.stature, rel=1e-12
        )
        assert p.model.anthropometry.body_mass == p.body_mass


def test_impairments_efforts_and_start_poses_follow_their_ranges_and_probabilities():
    spec = PopulationSpec(
        size=4000, seed=2, effort=Range(low=0.1, high=0.3),
        knee_flexion_weakness=Impairment(probability=0.25, size=Range(low=0.2, high=0.4)),
        hip_flexion_weakness=Impairment(probability=0.0, size=Range(low=0.5, high=0.5)),
        spasticity=Impairment(probability=0.5, size=Range(low=1.0, high=2.0)), spasticity_hip_ratio=0.5,
        tremor=Impairment(probability=1.0, size=Range(low=1.0, high=1.0)),
        q1_start_deg=Range(low=168.0, high=172.0), q2_start_deg=Range(low=20.0, high=20.0),
    )  # fmt: skip
    pats = sample_population(spec)
    n = len(pats)
    effort = np.array([p.model.effort for p in pats])
    assert effort.min() >= 0.1 and effort.max() <= 0.3 and abs(effort.mean() - 0.2) < 0.01
    knee = np.array([p.model.knee_flexion_strength for p in pats])
    weak = knee < 1.0
    assert abs(weak.mean() - 0.25) < 4 * math.sqrt(0.25 * 0.75 / n)
    assert np.all((knee[weak] >= 0.6 - 1e-12) & (knee[weak] <= 0.8 + 1e-12))
    assert all(p.model.hip_flexion_strength == 1.0 for p in pats)
    spastic = np.array([p.model.spasticity for p in pats])
    has = spastic[:, 1] > 0
    assert abs(has.mean() - 0.5) < 4 * math.sqrt(0.25 / n)
    assert np.allclose(spastic[has, 0], 0.5 * spastic[has, 1]) and np.all(spastic[~has] == 0.0)
    assert all(p.model.tremor_amplitude == 1.0 for p in pats)
    q0 = np.degrees(np.array([p.q0 for p in pats]))
    assert q0[:, 0].min() >= 168.0 and q0[:, 0].max() <= 172.0 and np.allclose(q0[:, 1], 20.0)


@pytest.mark.parametrize(
    "change, words",
    [
        ({"size": 0}, "size"),
        ({"effort": {"low": 0.5, "high": 0.2}}, "high must be ≥ low"),
        ({"effort": {"low": 0.5, "high": 1.5}}, "effort must lie in"),
        ({"knee_flexion_weakness": {"probability": 0.5, "size": {"low": 0.5, "high": 1.2}}}, "fraction"),
        ({"spasticity": {"probability": 1.5}}, "probability"),
        ({"female_fraction": float("nan")}, "female_fraction"),
        ({"height": 1.8}, "height"),
        (
            {
                "male": {
                    "stature_mean": 1.75,
                    "stature_sd": 0.07,
                    "log_mass_mean": 4.4,
                    "log_mass_sd": 0.2,
                    "correlation": 2,
                }
            },
            "correlation",
        ),
    ],
)
def test_a_bad_population_is_refused_naming_the_field(change, words):
    with pytest.raises(ValidationError) as err:
        PopulationSpec.model_validate({**PopulationSpec().model_dump(), **change})
    assert words in str(err.value)


def test_a_population_round_trips_through_json_and_an_index_outside_is_refused():
    spec = PopulationSpec(size=10, seed=5, female_fraction=0.3)
    again = PopulationSpec.model_validate_json(spec.model_dump_json())
    assert again == spec and sample_population(again) == sample_population(spec)
    with pytest.raises(IndexError):
        sample_patient(spec, 10)
