"""Which desired path a session walks: a normative speed group or a user file, and the path built from it.

A preset, a loop configuration, a study and the emulator all name their path this way, so the
choice and its one builder live in the model layer below all of them.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from exoffc_core.model import gait_data
from exoffc_core.model.gait_data import SPEED_GROUPS
from exoffc_core.model.gait_path import DEFAULT_REGULARIZATION, WHOLE_STEP, GaitPath
from exoffc_core.model.path_geometry import Regularization
from exoffc_core.model.whole_step import WholeStep

Reference = Literal["rounded", "whole_step"]
REFERENCES: dict[str, Regularization | WholeStep] = {"rounded": DEFAULT_REGULARIZATION, "whole_step": WHOLE_STEP}
"""How each reference is made from the angles: ``rounded`` (regularization version 1, for constant speed) and
``whole_step`` (version 2, for natural timing; docs/path.md)."""


class PathChoice(BaseModel):
    """Which desired path: a normative speed group (with its convention and scaling) or a custom file."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    speed_group: str = Field("Free", description="Schwartz 2008 speed group")
    thigh_convention: Literal["thigh_vs_vertical", "hip_flexion"] = "thigh_vs_vertical"
    scaling: float = Field(1.0, ge=0.5, le=1.5, description="amplitude scaling of the angles about their mean")
    custom_file: str | None = Field(None, max_length=255, description="a user CSV instead of the normative data")
    reference: Reference = Field(
        "rounded", description="how the reference is made: 'rounded' (version 1, |κ| ≤ 50 1/m, for constant speed; "
        "files without the field) or 'whole_step' (version 2: the normative step kept, for natural timing)"
    )  # fmt: skip

    @field_validator("speed_group")
    @classmethod
    def _group(cls, v: str) -> str:
        if v not in SPEED_GROUPS:
            raise ValueError(f"speed_group must be one of {SPEED_GROUPS}, got {v!r}")
        return v

    @property
    def path_id(self) -> str:
        """A readable id of the choice (the hash of the built path is in ``path_hash``)."""
        base = self.custom_file or f"normative:{self.speed_group}:{self.thigh_convention}:x{self.scaling:g}"
        return base if self.reference == "rounded" else f"{base}:{self.reference}"


def build_path(choice: PathChoice, l1: float, l2: float) -> GaitPath:
    """The regularized reference path of ``choice`` for a leg l1, l2 [m]."""
    if choice.custom_file is not None:
        return GaitPath.from_csv(choice.custom_file, l1, l2, REFERENCES[choice.reference])
    angles = gait_data.normative_angles(choice.speed_group, choice.thigh_convention)
    if choice.scaling != 1.0:
        s = choice.scaling
        angles = gait_data.GaitAngles(
            angles.phase, angles.thigh.mean() + s * (angles.thigh - angles.thigh.mean()),
            angles.knee.mean() + s * (angles.knee - angles.knee.mean()), angles.closure_gap,
            f"{angles.source}, amplitude × {s:g}",
        )  # fmt: skip
    return GaitPath.from_angles(angles, l1, l2, REFERENCES[choice.reference])
