"""A virtual patient population: a validated description, sampled reproducibly from a seed.

``PopulationSpec`` describes who the patients are: the share of women, stature and body mass per
sex (stature and ln(mass) bivariate normal, from a published survey: ``BODY_SOURCE``), the de Leva (1996) segment
ratios of ``anthropometry`` (length, mass, centre of mass and inertia fractions per sex; de Leva
gives means only, so every patient of a sex and stature has the same leg proportions),
voluntary effort, the impairments of ``patient.PatientModel`` (each present with a probability,
its size drawn from a range) and the start pose. ``sample_population`` draws patient i from its
own random stream ``(seed, i)``, so patient i is the same whatever the size of the study or the
chunk it is computed in, on any machine.

Stature is rounded to ``stature_resolution`` (default 5 mm, the precision of a clinical
measurement): the controller's path is built per leg length, and patients of one rounded stature
and sex share it. Degrees appear only in the ``*_deg`` fields (a file edge).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.sim.patient import PatientModel

BODY_SOURCE = (
    "NHANES 2017–March 2020, CDC/NCHS Body Measures (P_BMX) and Demographics (P_DEMO), examined adults ≥ 18 y, "
    "unweighted sample statistics (4081 men, 4221 women)"
)
"""Where the default stature and body-mass distributions come from; ``data/population_source.md`` gives the
copy used, the method and the caveats (unweighted: about 1.3 cm shorter than the weighted US estimates)."""


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class Range(_Strict):
    """A uniform distribution on [low, high] (low = high: a constant)."""

    low: float
    high: float

    @model_validator(mode="after")
    def _ordered(self) -> Range:
        if self.high < self.low:
            raise ValueError(f"range high must be ≥ low, got [{self.low}, {self.high}]")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        return float(self.low if self.high == self.low else rng.uniform(self.low, self.high))


class BodyDistribution(_Strict):
    """Stature [m] and body mass [kg] of one sex: stature and ln(body mass) bivariate normal.

    Body mass is right-skewed (skewness ≈ 1 in the source), so its logarithm is the normal one.
    Draws beyond ±``truncate_sd`` SD in either variable are drawn again.
    """

    stature_mean: float = Field(ge=1.0, le=2.2, description="[m]")
    stature_sd: float = Field(ge=0.0, le=0.3, description="[m]")
    log_mass_mean: float = Field(ge=math.log(20.0), le=math.log(200.0), description="mean of ln(mass [kg])")
    log_mass_sd: float = Field(ge=0.0, le=1.0, description="SD of ln(mass [kg])")
    correlation: float = Field(ge=-1.0, le=1.0, description="correlation of stature and ln(body mass)")
    truncate_sd: float = Field(3.0, gt=0.0, le=5.0, description="draws beyond this many SD are drawn again")

    def draw(self, rng: np.random.Generator) -> tuple[float, float]:
        """(stature [m], body mass [kg])."""
        r = self.correlation
        while True:
            z1, z2 = rng.standard_normal(2)
            z_mass = r * z1 + math.sqrt(max(0.0, 1.0 - r * r)) * z2
            if abs(z1) <= self.truncate_sd and abs(z_mass) <= self.truncate_sd:
                return (self.stature_mean + self.stature_sd * z1,
                        math.exp(self.log_mass_mean + self.log_mass_sd * z_mass))  # fmt: skip


class Impairment(_Strict):
    """An impairment present in a fraction ``probability`` of patients, its size uniform in ``size``."""

    probability: float = Field(0.0, ge=0.0, le=1.0)
    size: Range = Range(low=0.0, high=0.0)


class PopulationSpec(_Strict):
    """Who the virtual patients are; ``sample_population`` turns it into ``PatientModel`` s and start poses."""

    size: int = Field(1000, ge=1, le=1_000_000, description="number of patients")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="seed of the population")
    female_fraction: float = Field(0.5, ge=0.0, le=1.0, description="share of women")
    male: BodyDistribution = Field(default_factory=lambda: DEFAULT_BODIES["male"])
    female: BodyDistribution = Field(default_factory=lambda: DEFAULT_BODIES["female"])
    stature_resolution: float = Field(0.005, ge=0.0, le=0.05, description="stature rounded to this [m] (0: exact)")
    effort: Range = Field(Range(low=0.0, high=0.6), description="voluntary effort, fraction of the healthy gait torque")
    knee_flexion_weakness: Impairment = Field(
        Impairment(probability=0.3, size=Range(low=0.2, high=0.8)),
        description="size: fraction of knee flexion torque lost",
    )
    hip_flexion_weakness: Impairment = Field(
        Impairment(probability=0.2, size=Range(low=0.2, high=0.6)),
        description="size: fraction of hip flexion torque lost",
    )
    spasticity: Impairment = Field(
        Impairment(probability=0.2, size=Range(low=0.5, high=3.0)), description="size: knee resistance [N·m·s/rad]"
    )
    spasticity_hip_ratio: float = Field(0.5, ge=0.0, le=2.0, description="hip spasticity as a fraction of the knee's")
    tremor: Impairment = Field(
        Impairment(probability=0.1, size=Range(low=0.5, high=2.0)), description="size: tremor amplitude [N·m]"
    )
    tremor_frequency: Range = Field(Range(low=4.0, high=8.0), description="[Hz]")
    passive_damping: Range = Field(Range(low=0.2, high=2.0), description="passive joint damping [N·m·s/rad]")
    q1_start_deg: Range = Field(Range(low=165.0, high=175.0), description="start thigh angle q1 [deg]")
    q2_start_deg: Range = Field(Range(low=15.0, high=35.0), description="start knee angle q2 [deg]")

    @model_validator(mode="after")
    def _check(self) -> PopulationSpec:
        bounds = {  # the range each draw must stay in (PatientModel's own bounds)
            "knee_flexion_weakness": (self.knee_flexion_weakness.size, 0.0, 1.0, "a fraction of strength lost"),
            "hip_flexion_weakness": (self.hip_flexion_weakness.size, 0.0, 1.0, "a fraction of strength lost"),
            "effort": (self.effort, 0.0, 1.0, "a fraction"),
            "spasticity": (self.spasticity.size, 0.0, 100.0, "N·m·s/rad"),
            "tremor": (self.tremor.size, 0.0, 20.0, "N·m"),
            "passive_damping": (self.passive_damping, 0.0, 50.0, "N·m·s/rad"),
        }
        for name, (r, lo, hi, what) in bounds.items():
            if not (lo <= r.low and r.high <= hi):
                raise ValueError(f"{name} must lie in [{lo}, {hi}] ({what}), got [{r.low}, {r.high}]")
        if not (0.0 < self.tremor_frequency.low and self.tremor_frequency.high <= 20.0):
            raise ValueError("tremor_frequency must lie in (0, 20] Hz")
        return self


@dataclasses.dataclass(frozen=True)
class VirtualPatient:
    """One sampled patient: its index in the population, its body and its simulated-patient model."""

    index: int
    sex: Literal["male", "female"]
    stature: float
    """[m]."""
    body_mass: float
    """[kg]."""
    model: PatientModel
    q0: tuple[float, float]
    """Start pose [rad]."""

    def row(self) -> dict[str, float | int | str]:
        """The patient's columns of a study row (degrees at this file edge)."""
        m = self.model
        lp = m.leg_params()
        return {
            "patient": self.index, "sex": self.sex, "stature_m": round(self.stature, 4),
            "body_mass_kg": round(self.body_mass, 2), "thigh_length_m": round(lp.thigh_length, 4),
            "shank_length_m": round(lp.shank_length, 4), "effort": round(m.effort, 4),
            "knee_flexion_strength": round(m.knee_flexion_strength, 4),
            "hip_flexion_strength": round(m.hip_flexion_strength, 4),
            "spasticity_knee": round(m.spasticity[1], 4), "tremor_amplitude_Nm": round(m.tremor_amplitude, 4),
            "passive_damping": round(m.passive_damping, 4),
            "q1_start_deg": round(math.degrees(self.q0[0]), 3), "q2_start_deg": round(math.degrees(self.q0[1]), 3),
        }  # fmt: skip


def sample_patient(spec: PopulationSpec, index: int) -> VirtualPatient:
    """Patient ``index`` of the population, from its own stream (seed, index): the same in any chunk."""
    if not (0 <= index < spec.size):
        raise IndexError(f"patient index {index} outside the population of {spec.size}")
    rng = np.random.default_rng([spec.seed, index])
    sex: Literal["male", "female"] = "female" if rng.uniform() < spec.female_fraction else "male"
    body = spec.female if sex == "female" else spec.male
    stature, mass = body.draw(rng)
    if spec.stature_resolution > 0.0:
        stature = round(stature / spec.stature_resolution) * spec.stature_resolution
    anthropometry = Anthropometry(body_mass=mass, height=stature, sex=sex)

    def present(impairment: Impairment) -> float:
        # Always two draws, so one impairment's probability does not shift the others' streams.
        hit, size = rng.uniform(), impairment.size.draw(rng)
        return size if hit < impairment.probability else 0.0

    effort = spec.effort.draw(rng)
    knee_loss, hip_loss = present(spec.knee_flexion_weakness), present(spec.hip_flexion_weakness)
    spastic, tremor = present(spec.spasticity), present(spec.tremor)
    model = PatientModel(
        anthropometry=anthropometry, effort=effort,
        knee_flexion_strength=1.0 - knee_loss, hip_flexion_strength=1.0 - hip_loss,
        spasticity=(spec.spasticity_hip_ratio * spastic, spastic),
        tremor_amplitude=tremor, tremor_frequency=spec.tremor_frequency.draw(rng),
        passive_damping=spec.passive_damping.draw(rng),
    )  # fmt: skip
    q0 = (math.radians(spec.q1_start_deg.draw(rng)), math.radians(spec.q2_start_deg.draw(rng)))
    return VirtualPatient(index, sex, stature, mass, model, q0)


def sample_population(spec: PopulationSpec, indices: Sequence[int] | None = None) -> list[VirtualPatient]:
    """The patients ``indices`` (default: all ``spec.size``) of the population."""
    return [sample_patient(spec, int(i)) for i in (range(spec.size) if indices is None else indices)]


DEFAULT_BODIES: dict[str, BodyDistribution] = {
    "male": BodyDistribution(stature_mean=1.7383, stature_sd=0.0766, log_mass_mean=4.4540, log_mass_sd=0.2323,
                             correlation=0.447),
    "female": BodyDistribution(stature_mean=1.6014, stature_sd=0.0706, log_mass_mean=4.3132, log_mass_sd=0.2648,
                               correlation=0.352),
}  # fmt: skip
"""Per sex, from ``BODY_SOURCE`` (``data/population_source.md``, section 1): stature mean and SD [m], ln(mass [kg])
mean and SD, Pearson r(stature, ln mass)."""
