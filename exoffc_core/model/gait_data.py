"""Normative gait angles shipped with exoffc (Schwartz et al. 2008; data/SOURCE.md) and user CSVs.

Angles are read in degrees (the file edge) and returned in radians. The thigh angle is
measured from the vertical: by default hip flexion − pelvic tilt (the sagittal thigh angle
in the lab), or plain hip flexion (the pelvis taken as upright) when asked.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np

from exoffc_core.errors import PathError

SPEED_GROUPS = ("Very Slow", "Slow", "Free", "Fast", "Very Fast")
ThighConvention = Literal["thigh_vs_vertical", "hip_flexion"]
MAX_CSV_BYTES = 2_000_000


def gait_events() -> dict[str, dict[str, tuple[float, float]]]:
    """The normative gait events per speed group: event → group → (mean, SD) as fractions of the cycle (Schwartz
    2008, its "Cycle Events" sheet, shipped as ``data/gait_events.csv``: data/SOURCE.md)."""
    text = resources.files("exoffc_core").joinpath("data/gait_events.csv").read_text()
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for line, row in enumerate(_read_rows(text, "gait_events.csv"), start=2):
        mean = _number(row, "mean_cycle_fraction", "gait_events.csv", line)
        sd = _number(row, "sd_cycle_fraction", "gait_events.csv", line)
        out.setdefault(row["event"], {})[row["speed_group"]] = (mean, sd)
    return out


@dataclasses.dataclass(frozen=True)
class GaitAngles:
    """One gait cycle of joint angles sampled in gait phase (phase in [0, 1), no duplicate end)."""

    phase: np.ndarray
    """Gait-cycle fraction, 0 = initial contact, strictly increasing in [0, 1), shape (N,)."""
    thigh: np.ndarray
    """Thigh flexion from the vertical [rad], shape (N,)."""
    knee: np.ndarray
    """Knee flexion [rad], shape (N,)."""
    closure_gap: tuple[float, float]
    """(thigh, knee) [rad]: value at 100 % minus value at 0 %, removed by ``close_cycle``."""
    source: str
    """Human-readable provenance."""


def _read_rows(text: str, what: str) -> list[dict[str, str]]:
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        raise PathError(f"{what}: empty file, expected a CSV with a header row")
    return list(reader)


def _number(row: dict[str, str], key: str, what: str, line: int) -> float:
    raw = row.get(key)
    try:
        value = float(raw)  # type: ignore[arg-type]  # a CSV cell (str or None): a bad one raises, caught below
    except (TypeError, ValueError):
        raise PathError(f"{what}, line {line}: column {key!r} must be a number, got {raw!r}") from None
    if not math.isfinite(value):
        raise PathError(f"{what}, line {line}: column {key!r} must be finite, got {raw!r}")
    return value


def _close_cycle(pct: np.ndarray, thigh: np.ndarray, knee: np.ndarray, source: str) -> GaitAngles:
    """Make a sampled cycle periodic: the 100 % sample's mismatch with 0 % is removed as a linear drift.

    The data's 0 % and 100 % rows belong to two different strides, so they differ slightly
    (Free group: 0.14° thigh, 0.18° knee). Subtracting (phase × gap) makes the 100 % row equal
    the 0 % row, a change of at most the gap itself anywhere, and then the duplicate end row is dropped.
    """
    phase = pct / 100.0
    if phase[-1] < 1.0 - 1e-9:
        # Not sampled up to 100 %: treat the samples as already one full cycle.
        return GaitAngles(phase, thigh, knee, (0.0, 0.0), source)
    gap = (float(thigh[-1] - thigh[0]), float(knee[-1] - knee[0]))
    thigh = thigh - phase * gap[0]
    knee = knee - phase * gap[1]
    return GaitAngles(phase[:-1], thigh[:-1], knee[:-1], gap, source)


def normative_angles(speed_group: str = "Free", thigh_convention: ThighConvention = "thigh_vs_vertical") -> GaitAngles:
    """Mean angles of one Schwartz 2008 speed group, closed into a periodic cycle."""
    if speed_group not in SPEED_GROUPS:
        raise PathError(f"speed_group must be one of {SPEED_GROUPS}, got {speed_group!r}")
    if thigh_convention not in ("thigh_vs_vertical", "hip_flexion"):
        raise PathError(f"thigh_convention must be 'thigh_vs_vertical' or 'hip_flexion', got {thigh_convention!r}")
    text = resources.files("exoffc_core").joinpath("data/normative_gait_all_speeds.csv").read_text()
    rows = [r for r in _read_rows(text, "normative data") if r["speed_group"] == speed_group]
    what = "normative data"
    pct = np.array([_number(r, "cycle_pct", what, i) for i, r in enumerate(rows)])
    hip = np.array([_number(r, "hip_flexion_deg", what, i) for i, r in enumerate(rows)])
    knee = np.array([_number(r, "knee_flexion_deg", what, i) for i, r in enumerate(rows)])
    tilt = np.array([_number(r, "pelvic_tilt_deg", what, i) for i, r in enumerate(rows)])
    thigh = hip - tilt if thigh_convention == "thigh_vs_vertical" else hip
    source = f"Schwartz et al. 2008, {speed_group} speed, mean, thigh = " + (
        "hip flexion − pelvic tilt" if thigh_convention == "thigh_vs_vertical" else "hip flexion"
    )
    return _close_cycle(pct, np.radians(thigh), np.radians(knee), source)


def read_user_csv(path: str | Path) -> tuple[str, np.ndarray, np.ndarray | None]:
    """Read a user path file: either (cycle_pct, hip_flexion_deg, knee_flexion_deg) or (x_m, y_m).

    Returns ``("angles", phase_pct, angles_deg (N, 2))`` or ``("points", xy (N, 2), None)``.
    Raises ``PathError`` naming the file, line and column on any malformed content.
    """
    p = Path(path)
    what = f"path file {str(p)!r}"
    if not p.is_file():
        raise PathError(f"{what}: no such file")
    if p.stat().st_size > MAX_CSV_BYTES:
        raise PathError(f"{what}: larger than {MAX_CSV_BYTES} bytes; a gait cycle needs far fewer rows")
    try:
        text = p.read_text(encoding="utf-8-sig")  # tolerate the BOM of spreadsheet exports
    except UnicodeDecodeError:
        raise PathError(f"{what}: not a UTF-8 text file") from None
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        raise PathError(f"{what}: empty file, expected a CSV with a header row")
    cols = {c.strip() for c in reader.fieldnames}
    rows = [{k.strip() if isinstance(k, str) else k: v for k, v in r.items()} for r in reader]
    keys: tuple[str, ...]
    if {"cycle_pct", "hip_flexion_deg", "knee_flexion_deg"} <= cols:
        keys = ("cycle_pct", "hip_flexion_deg", "knee_flexion_deg")
        kind = "angles"
    elif {"x_m", "y_m"} <= cols:
        keys = ("x_m", "y_m")
        kind = "points"
    else:
        raise PathError(
            f"{what}: expected columns cycle_pct,hip_flexion_deg,knee_flexion_deg (joint angles) "
            f"or x_m,y_m (foot points in the hip frame), got {sorted(cols)}"
        )
    if len(rows) < 8:
        raise PathError(f"{what}: {len(rows)} data rows; a closed gait loop needs at least 8")
    data = np.array([[_number(r, k, what, i + 2) for k in keys] for i, r in enumerate(rows)])
    if kind == "points":
        return kind, data, None
    pct = data[:, 0]
    if np.any(np.diff(pct) <= 0):
        raise PathError(f"{what}: cycle_pct must be strictly increasing")
    if pct[0] != 0.0 or not (pct[-1] == 100.0 or pct[-1] < 100.0):
        raise PathError(f"{what}: cycle_pct must start at 0 and end at or below 100, got {pct[0]}..{pct[-1]}")
    return kind, pct, data[:, 1:]


def angles_from_user_csv(pct: np.ndarray, angles_deg: np.ndarray, source: str) -> GaitAngles:
    """Close a user's (cycle_pct, hip, knee) table into a periodic cycle (hip taken as thigh from vertical)."""
    return _close_cycle(pct, np.radians(angles_deg[:, 0]), np.radians(angles_deg[:, 1]), source)


def normative_table(speed_group: str = "Free") -> dict[str, np.ndarray]:
    """The shipped Schwartz 2008 columns of one speed group as arrays (degrees, as in the file).

    Keys: cycle_pct, hip_flexion_deg, hip_flexion_sd_deg, knee_flexion_deg, knee_flexion_sd_deg,
    pelvic_tilt_deg, pelvic_tilt_sd_deg (mean and one SD across subjects, at 2 % steps).
    """
    if speed_group not in SPEED_GROUPS:
        raise PathError(f"speed_group must be one of {SPEED_GROUPS}, got {speed_group!r}")
    text = resources.files("exoffc_core").joinpath("data/normative_gait_all_speeds.csv").read_text()
    rows = [r for r in _read_rows(text, "normative data") if r["speed_group"] == speed_group]
    keys = [k for k in rows[0] if k != "speed_group"]
    return {k: np.array([_number(r, k, "normative data", i) for i, r in enumerate(rows)]) for k in keys}


FOOT_OFF: dict[str, float] = {group: mean for group, (mean, _) in gait_events()["ipsilateral_foot_off"].items()}
"""Gait phase of ipsilateral foot off (the end of stance) per speed group: 0.68 (Very Slow) to 0.56 (Very Fast)."""


def hip_flexion_from_thigh(q1: np.ndarray, cycle_pct: np.ndarray, speed_group: str = "Free") -> np.ndarray:
    """Hip flexion [rad] of a thigh at q1 (from the upward vertical, ``conventions``) at ``cycle_pct`` [% gait
    cycle]: the thigh's flexion π − q1 plus the normative mean pelvic tilt there (the pelvis is not measured), so
    it compares with the normative hip flexion. Vectorized."""
    t = normative_table(speed_group)
    tilt = np.interp(np.asarray(cycle_pct, dtype=float), t["cycle_pct"], np.radians(t["pelvic_tilt_deg"]))
    return np.pi - np.asarray(q1, dtype=float) + tilt
