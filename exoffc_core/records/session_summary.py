"""What a report says of one recorded session: its facts, its per-cycle figures, every change of gains and levels
with who made it and when, its faults and stops, its notes and marks, and the gait of its first and last minute.

Times are the loop clock's, from the recording's first row [s]. The per-cycle figures are the dashboard's
(``runtime.metrics.cycles_from_history``, the same rules as the loop's own tracker); the gait curves are
``gait_curves``'. Nothing here names the patient beyond the preset's pseudonymous id.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from exoffc_core.model.gait_data import SPEED_GROUPS
from exoffc_core.records.gait_curves import GaitCurves, gait_curves
from exoffc_core.runtime.metrics import CycleMetrics, cycles_from_history
from exoffc_core.runtime.recording_file import Recording

GAIT_WINDOW_S = 60.0
"""The first and the last minute of the session are compared."""
GAIN_NAMES = {
    "tunnel_half_width": ("D_t", 1e3, "mm"), "tangential_push": ("K_ft", 1.0, "N"),
    "tangential_damping": ("K_dt", 1.0, "N·s/m"), "normal_damping": ("K_dn", 1.0, "N·s/m"),
    "normal_scale": ("D_n", 1e3, "mm"), "normal_exponent": ("n", 1.0, ""), "cadence": ("cadence", 120.0, "steps/min"),
}  # fmt: skip
"""The gains a report names, with their symbol, the factor to the unit it shows and that unit."""
CHANGE_KINDS = {"SetGains", "SetTunnelWidth", "SetAssistance", "SetCompensation", "LoadSettings", "SetMode",
                "FreezeAdaptation", "UnfreezeAdaptation", "ResetAdaptation", "SetSafetyLimits", "SetSpeedFactor",
                "SetPatient", "StartProgression", "StopProgression", "PauseProgression", "SetProgressionSettings",
                "StartCatchCycles", "StopCatchCycles", "SetCatchSettings", "progression", "catch"}  # fmt: skip
SAFETY_KINDS = {"fault", "fault_cleared", "Stop", "ResetFault", "Arm", "Disarm", "loop_stopped"}
_SAFETY_TEXT = {"Stop": "STOP pressed", "ResetFault": "fault reset", "Arm": "armed", "Disarm": "disarmed"}


@dataclasses.dataclass(frozen=True)
class Entry:
    """One line of the report's lists: when [s of the session], who, what."""

    t: float
    who: str
    what: str
    refused: str = ""
    """Why the loop refused it ("" when it took it)."""


@dataclasses.dataclass(frozen=True)
class SessionSummary:
    preset_name: str
    patient_id: str
    started_wall: str | None
    t0: float
    """The loop time of the first row [s] (the cycles' ``t_start`` are on the loop clock; the entries' from t0)."""
    duration_s: float
    rate_hz: float
    rows: int
    dropped_rows: int
    finished: bool
    stop_reason: str
    plant: str
    mode: str
    speed_group: str
    code_version: dict[str, Any]
    gains_at_start: dict[str, Any]
    assistance_at_start: float
    cycles: list[CycleMetrics]
    changes: list[Entry]
    safety: list[Entry]
    notes: list[Entry]
    first_minute: GaitCurves | None
    last_minute: GaitCurves | None

    @property
    def cadence(self) -> float:
        """Median cadence over the completed cycles [steps/min] (two steps a cycle); NaN without one."""
        if not self.cycles:
            return math.nan
        return 120.0 / float(np.median([c.duration for c in self.cycles]))

    @property
    def median_rms_mm(self) -> float:
        """Median RMS |d| over the cycles that have one [mm] (a cycle cut by a fault or STOP has NaN)."""
        return 1e3 * _median([c.rms_abs_d for c in self.cycles])

    @property
    def robot_share(self) -> float:
        """The robot's part of the positive work over the whole session, in [0, 1] (NaN with none)."""
        robot = sum(c.robot_positive_work_total for c in self.cycles)
        patient = sum(c.patient_positive_work_total for c in self.cycles)
        return robot / (robot + patient) if robot + patient > 0 else math.nan

    def figures(self) -> dict[str, Any]:
        """The session's line of the patient's progress (``session_folders`` index, the report's trend)."""
        levels = [c.field_level for c in self.cycles]
        comp = [c.compensation_level for c in self.cycles]
        return {"duration_s": round(self.duration_s, 3), "cycles": len(self.cycles),
                "median_rms_mm": _round(self.median_rms_mm), "mean_field_level": _round(_mean(levels)),
                "mean_compensation_level": _round(_mean(comp)), "robot_share": _round(self.robot_share),
                "cadence_steps_per_min": _round(self.cadence)}  # fmt: skip


def _finite(values: list[float]) -> list[float]:
    return [v for v in values if math.isfinite(v)]


def _mean(values: list[float]) -> float:
    values = _finite(values)
    return float(np.mean(values)) if values else math.nan


def _median(values: list[float]) -> float:
    values = _finite(values)
    return float(np.median(values)) if values else math.nan


def _round(x: float) -> float | None:
    return None if not math.isfinite(x) else round(x, 4)


def summarize(recording: Recording) -> SessionSummary:
    """The report's view of ``recording`` (its rows streamed from disk)."""
    settings = recording.settings
    rows = recording.rows
    rate = float(settings.get("rate_hz", 1000.0))
    path = settings.get("path", {})
    l1, l2, length = float(path.get("l1_m", 0.494)), float(path.get("l2_m", 0.405)), float(path.get("length_m", 1.0))
    t = recording.column("t")
    t0 = float(t[0]) if len(t) else 0.0
    preset = settings.get("preset") or {}
    group = _speed_group(path)
    events = recording.events
    gains = dict(settings.get("gains") or {})
    return SessionSummary(
        preset_name=str(preset.get("name", "")), patient_id=str(preset.get("patient_id", "")),
        started_wall=settings.get("session_started") or recording.meta.get("started_wall"),
        t0=t0, duration_s=len(rows) / rate, rate_hz=rate, rows=len(rows),
        dropped_rows=int(recording.meta.get("dropped_rows") or 0), finished=recording.finished,
        stop_reason=str(recording.meta.get("stop_reason") or ""), plant=str(settings.get("plant", "")),
        mode=str(settings.get("mode", "")), speed_group=group, code_version=settings.get("code_version") or {},
        gains_at_start=gains, assistance_at_start=float(settings.get("assistance", math.nan)),
        cycles=cycles_from_history(rows, length, 1.0 / rate) if len(rows) else [],
        changes=_changes(events, t0, gains),
        safety=[_entry(e, t0, _safety_text(e)) for e in events if e.get("kind") in SAFETY_KINDS],
        notes=[_entry(e, t0, _note_text(e)) for e in events if e.get("kind") == "Note" and _accepted(e)],
        first_minute=_curves(rows[t - t0 < GAIT_WINDOW_S], l1, l2, group) if len(rows) else None,
        last_minute=_curves(rows[t > t[-1] - GAIT_WINDOW_S], l1, l2, group) if len(rows) else None,
    )  # fmt: skip


def _speed_group(path: dict) -> str:
    choice = path.get("choice") or {}
    group = choice.get("speed_group")
    if group in SPEED_GROUPS:
        return str(group)
    source = str(path.get("source", ""))  # recordings made before the choice was kept: the source names it
    return next((g for g in SPEED_GROUPS if f"{g} speed" in source), "Free")


def _curves(rows: np.ndarray, l1: float, l2: float, group: str) -> GaitCurves | None:
    curves = gait_curves(rows, l1, l2, group)
    return curves if curves.cycles >= 1.0 else None


def _entry(e: dict, t0: float, what: str) -> Entry:
    detail = e.get("detail")
    refused = ""
    if isinstance(detail, dict) and detail.get("accepted") is False:
        refused = str(detail.get("reason") or "refused")
    return Entry(float(e.get("t", math.nan)) - t0, str(e.get("sender", "")), what, refused)


def _accepted(e: dict) -> bool:
    detail = e.get("detail")
    return not (isinstance(detail, dict) and detail.get("accepted") is False)


def _command(e: dict) -> dict:
    detail = e.get("detail")
    command = detail.get("command") if isinstance(detail, dict) else None
    return command if isinstance(command, dict) else {}


def _note_text(e: dict) -> str:
    c = _command(e)
    label, text = str(c.get("label", "")), str(c.get("text", ""))
    return f"[{label}] {text}".strip() if label else text


def _safety_text(e: dict) -> str:
    kind, detail = e.get("kind"), e.get("detail")
    if kind == "fault":
        return f"fault: {detail}"
    if kind == "fault_cleared":
        return "fault cleared"
    if kind == "loop_stopped":
        return "the loop stopped"
    return _SAFETY_TEXT.get(str(kind), str(kind))


def gain_text(name: str, value: Any) -> str:
    """One gain of ``GAIN_NAMES`` as a reader sees it: its symbol, its value in the display unit ("K_ft 50 N")."""
    symbol, factor, unit = GAIN_NAMES[name]
    if value is None:
        return f"{symbol} off"
    return f"{symbol} {float(value) * factor:.4g}{(' ' + unit) if unit else ''}"


def _gain_changes(before: dict, after: dict) -> list[str]:
    out = []
    for name in GAIN_NAMES:
        if name in after and before.get(name) != after.get(name):
            symbol, factor, unit = GAIN_NAMES[name]
            old, new = ("off" if v is None else f"{float(v) * factor:.4g}" for v in (before.get(name), after[name]))
            out.append(f"{symbol} {old} → {new}{(' ' + unit) if unit else ''}")
    if before.get("adaptation") != after.get("adaptation") and "adaptation" in after:
        out.append("adaptation gains changed")
    return out


def _changes(events: list, t0: float, gains: dict) -> list[Entry]:
    """Every change of gains and levels, in order; a gain edit names what it changed (against the gains in force)."""
    out = []
    current = dict(gains)
    for e in events:
        kind = e.get("kind")
        if kind not in CHANGE_KINDS:
            continue
        c = _command(e)
        if kind in ("SetGains", "LoadSettings") and isinstance(c.get("gains"), dict):
            new = c["gains"]
            parts = _gain_changes(current, new) or ["gains unchanged"]
            if kind == "LoadSettings":
                parts = [f"preset settings loaded: field {100 * float(c.get('assistance', math.nan)):.0f} %, "
                         f"compensation {100 * float(c.get('compensation', math.nan)):.0f} %", *parts]  # fmt: skip
            if _accepted(e):
                current = dict(new)
            what = "; ".join(parts)
        elif kind == "SetTunnelWidth":
            what = f"D_t → {1e3 * float(c.get('half_width', math.nan)):.4g} mm"
            if _accepted(e):
                current["tunnel_half_width"] = c.get("half_width")
        elif kind in ("SetAssistance", "SetCompensation"):
            what = f"{'field' if kind == 'SetAssistance' else 'compensation'} level → {100 * float(c['level']):.0f} %"
        elif kind == "SetMode":
            what = f"mode → {c.get('mode')}"
        elif kind in ("progression", "catch"):
            detail = e.get("detail")
            what = f"{kind}: " + (", ".join(f"{k} {v}" for k, v in detail.items()) if isinstance(detail, dict)
                                  else str(detail))  # fmt: skip
        else:
            what = str(kind)
        out.append(_entry(e, t0, what))
    return out
