"""Leg parameters of other patients from body mass and height (de Leva 1996 segment ratios).

Source: de Leva P. *Adjustments to Zatsiorsky–Seluyanov's segment inertia parameters.*
J. Biomech. 29(9):1223–1230, 1996, **Table 4** (p. 1229): segment lengths (mean lengths of the
reference subjects, here taken relative to their mean stature, 1741 mm male and 1735 mm female),
masses as a fraction of body mass, centre of mass position along the segment from the proximal
joint, and the sagittal radius of gyration about the centre of mass, as a fraction of segment length.

The model's shank carries the foot as a point mass at its distal end (the model's "foot" is the
ankle), and an optional exoskeleton link mass per segment at a given fraction of its length.
Human segments have their COM on the link axis (c = 0).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from exoffc_core.model.leg_model import LegParams

DE_LEVA_1996_TABLE_4: dict[str, dict[str, Any]] = {
    "male": {
        "stature_mm": 1741.0,
        "thigh": {"length_mm": 422.2, "mass": 0.1416, "com": 0.4095, "gyration": 0.329},
        "shank": {"length_mm": 434.0, "mass": 0.0433, "com": 0.4459, "gyration": 0.255},
        "foot": {"mass": 0.0137},
    },
    "female": {
        "stature_mm": 1735.0,
        "thigh": {"length_mm": 368.5, "mass": 0.1478, "com": 0.3612, "gyration": 0.369},
        "shank": {"length_mm": 432.3, "mass": 0.0481, "com": 0.4416, "gyration": 0.271},
        "foot": {"mass": 0.0129},
    },
}
"""de Leva (1996) Table 4, adjusted Zatsiorsky–Seluyanov parameters (thigh: hip → knee; shank: knee → ankle)."""


class Anthropometry(BaseModel):
    """A patient's body, from which the true leg parameters follow (the controller knows only l1, l2)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    body_mass: float = Field(70.0, ge=15.0, le=250.0, description="body mass [kg]")
    height: float = Field(1.75, ge=0.9, le=2.3, description="stature [m]")
    sex: Literal["male", "female"] = "male"
    exo_thigh_mass: float = Field(0.0, ge=0.0, le=30.0, description="exoskeleton thigh link mass [kg]")
    exo_shank_mass: float = Field(0.0, ge=0.0, le=30.0, description="exoskeleton shank link mass [kg]")
    exo_com_fraction: float = Field(0.5, gt=0.0, lt=1.0, description="exoskeleton link COM along the link (fraction)")

    def leg_params(self, gravity: float = 9.81) -> LegParams:
        """True LegParams of this body (de Leva Table 4, foot lumped at the ankle, plus the exoskeleton)."""
        t = DE_LEVA_1996_TABLE_4[self.sex]
        scale = self.height * 1000.0 / t["stature_mm"]
        l1 = t["thigh"]["length_mm"] * scale / 1000.0
        l2 = t["shank"]["length_mm"] * scale / 1000.0

        def link(length: float, mass: float, com: float, gyration: float, extra: list[tuple[float, float]]):
            # extra: point masses (mass [kg], position along the link [m]); returns m, p, I about COM.
            parts = [(mass, com * length, mass * (gyration * length) ** 2)] + [(m, x, 0.0) for m, x in extra]
            m_total = sum(m for m, _, _ in parts)
            p = sum(m * x for m, x, _ in parts) / m_total
            inertia = sum(i + m * (x - p) ** 2 for m, x, i in parts)
            return m_total, p, inertia

        f = self.exo_com_fraction
        m1, p1, i1 = link(
            l1, t["thigh"]["mass"] * self.body_mass, t["thigh"]["com"], t["thigh"]["gyration"],
            [(self.exo_thigh_mass, f * l1)] if self.exo_thigh_mass > 0 else [],
        )  # fmt: skip
        m2, p2, i2 = link(
            l2, t["shank"]["mass"] * self.body_mass, t["shank"]["com"], t["shank"]["gyration"],
            [(t["foot"]["mass"] * self.body_mass, l2)]
            + ([(self.exo_shank_mass, f * l2)] if self.exo_shank_mass > 0 else []),
        )  # fmt: skip
        return LegParams(
            thigh_length=l1, shank_length=l2, thigh_mass=m1, shank_mass=m2,
            thigh_com_along=p1, shank_com_along=p2, thigh_com_perp=0.0, shank_com_perp=0.0,
            thigh_inertia=i1, shank_inertia=i2, gravity=gravity,
        )  # fmt: skip
