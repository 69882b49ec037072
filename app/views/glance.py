"""The session at a glance: the figures a therapist reads from across the room, and the patient's screen's state.

One computation (``glance``) feeds both screens: the clinician's panel (``glance_html``, large type at the top
of every browser's panel) and the patient's page (``Glance.for_patient``, JSON). A step is half a gait cycle,
so steps = 2 × completed cycles; the cadence is that of the last completed cycle, 2 steps per cycle time.
The last cycle's RMS |d| is judged against the progression's RMS target (``ProgressionSettings.rms_target``,
set in the Progression tab), the one tracking target of the session.
"""

from __future__ import annotations

import dataclasses
import html
import math

from exoffc_app.views.scene import state_word
from exoffc_core.presets.session_goal import SessionGoal
from exoffc_core.runtime.telemetry import Telemetry

NEAR_FACTOR = 1.5
"""A cycle with RMS |d| above the target but at most this × the target is "near"; beyond it, "off"."""
VERDICT_COLORS = {"on": "#1b7f3b", "near": "#b35c00", "off": "#b00020", "none": "#555555"}
"""Green on target, amber near it, red off it, grey before the first cycle."""
VERDICT_WORDS = {"on": "on target", "near": "near target", "off": "off target", "none": "no cycle yet"}
ENCOURAGEMENT = {
    "on": "Great walking: you are on target!",
    "near": "Nearly there: follow the path",
    "off": "Follow the path: let the leg guide you",
    "none": "Start walking",
}
"""What the patient's screen says for the last cycle's verdict (while the leg runs)."""


@dataclasses.dataclass(frozen=True)
class Glance:
    """The session's figures now (SI)."""

    state: str
    """RUNNING, PAUSED, DISARMED, FAULT or STOPPED (latched)."""
    session_time_s: float
    cycles: int
    steps: int
    cadence_steps_per_min: float
    """Of the last completed cycle (NaN before the first)."""
    last_rms_d: float
    """RMS |d| of the last completed cycle [m] (NaN before the first)."""
    target_rms_d: float
    """The target the last cycle is judged against [m]."""
    verdict: str
    """"on", "near", "off" (``NEAR_FACTOR``) or "none"."""
    field_level: float
    compensation_level: float
    d: float
    """Signed distance to the path now [m] (NaN when the controller gives none)."""
    tunnel_half_width: float
    goal: str
    """The session goal in words ("1000 steps", "20 min", "no goal")."""
    goal_progress: float | None
    """Fraction of the goal reached in [0, 1] (None: no goal)."""

    def for_patient(self) -> dict:
        """The patient's screen's state (JSON-ready: plain numbers, None for what is unknown, mm and %)."""

        def mm(x: float) -> float | None:
            return round(1e3 * x, 2) if math.isfinite(x) else None

        running = self.state == "RUNNING"
        return {
            "state": self.state,
            "running": running,
            "d_mm": mm(self.d),
            "tunnel_mm": mm(self.tunnel_half_width),
            "target_mm": mm(self.target_rms_d),
            "last_rms_mm": mm(self.last_rms_d),
            "verdict": self.verdict,
            "message": ENCOURAGEMENT[self.verdict] if running else _stopped_message(self.state),
            "steps": self.steps,
            "goal": self.goal,
            "goal_pct": None if self.goal_progress is None else round(100.0 * self.goal_progress, 1),
            "session_time_s": round(self.session_time_s, 1),
        }


def _stopped_message(state: str) -> str:
    if state.startswith("STOPPED") or state == "FAULT":
        return "Stopped: your therapist is with you"
    return "Paused: rest a moment" if state == "PAUSED" else "Waiting for your therapist"


def verdict(rms_d: float, target: float) -> str:
    """ "on" (RMS ≤ target), "near" (≤ ``NEAR_FACTOR`` × target), "off", or "none" (no cycle: NaN)."""
    if not math.isfinite(rms_d):
        return "none"
    if rms_d <= target:
        return "on"
    return "near" if rms_d <= NEAR_FACTOR * target else "off"


def glance(t: Telemetry, cycles: list, target_rms_d: float, goal: SessionGoal, period: float = 0.001) -> Glance:
    """The figures of snapshot ``t`` with the session's completed ``cycles`` (``CycleMetrics``, oldest first).

    The session time is the loop's clock, ticks × ``period`` [s]: it runs from the session's start, pauses
    included, and unlike the plant's own time (telemetry ``t``) it does not restart on Reset pose.
    """
    n = len(cycles)
    steps = 2 * n
    last = cycles[-1] if cycles else None
    cadence = 120.0 / last.duration if last is not None and last.duration > 0.0 else math.nan
    rms = last.rms_abs_d if last is not None else math.nan
    word = state_word(int(t.flags)) or "RUNNING"
    session_time = float(t.tick) * period
    return Glance(
        state=word, session_time_s=session_time, cycles=n, steps=steps, cadence_steps_per_min=cadence,
        last_rms_d=rms, target_rms_d=target_rms_d, verdict=verdict(rms, target_rms_d),
        field_level=float(t.assistance), compensation_level=float(t.compensation), d=float(t.d),
        tunnel_half_width=float(t.tunnel_half_width), goal=goal.describe(),
        goal_progress=goal.progress(steps, session_time),
    )  # fmt: skip


def _tile(label: str, value: str, unit: str = "", color: str = "#1a1a1a", key: str = "", data: str = "") -> str:
    return (
        f"<div data-glance='{key}'{data} style='flex:1 1 30%;min-width:6.5em;padding:2px 4px'>"
        f"<div style='font-size:0.72em;color:#555;text-transform:uppercase;letter-spacing:0.04em'>{label}</div>"
        f"<div style='font-size:1.9em;font-weight:700;line-height:1.1;color:{color}'>{value}"
        f"<span style='font-size:0.45em;font-weight:500;color:#555'> {unit}</span></div></div>"
    )


def _fmt(x: float, spec: str) -> str:
    return format(x, spec) if math.isfinite(x) else "—"


def glance_html(g: Glance) -> str:
    """The at-a-glance panel: large figures in three rows, the last cycle coloured against its target, the goal."""
    color = VERDICT_COLORS[g.verdict]
    minutes, seconds = divmod(int(g.session_time_s), 60)
    tiles = [
        _tile("Steps", f"{g.steps}", f"({g.cycles} cycles)", key="steps"),
        _tile("Cadence", _fmt(g.cadence_steps_per_min, ".0f"), "steps/min", key="cadence"),
        _tile(
            "Session time",
            f"{minutes}:{seconds:02d}",
            "min:s",
            key="time",
            data=f" data-seconds='{g.session_time_s:.1f}'",
        ),
        _tile("Last cycle RMS |d|", _fmt(1e3 * g.last_rms_d, ".1f"), "mm", color=color, key="rms"),
        _tile("Field", f"{100 * g.field_level:.0f}", "%", key="field"),
        _tile("Compensation", f"{100 * g.compensation_level:.0f}", "%", key="compensation"),
    ]
    verdict_line = (
        f"<div data-glance='verdict' data-verdict='{g.verdict}' style='font-size:0.85em;font-weight:600;"
        f"color:{color}'>{VERDICT_WORDS[g.verdict]} (target ≤ {1e3 * g.target_rms_d:.1f} mm, Progression tab)</div>"
    )
    if g.goal_progress is None:
        goal = "<div style='font-size:0.8em;color:#555'>Session goal: none (set one in the Session tab)</div>"
    else:
        pct = 100.0 * g.goal_progress
        bar = "#1b7f3b" if pct >= 100.0 else "#2860a0"
        goal = (
            f"<div data-glance='goal' data-progress='{pct:.1f}' style='font-size:0.85em'>Goal {html.escape(g.goal)}: "
            f"<b>{pct:.0f} %</b><div style='height:12px;background:#e3e7ee;border-radius:6px;overflow:hidden'>"
            f"<div style='height:100%;width:{pct:.1f}%;background:{bar}'></div></div></div>"
        )
    return (
        f"<div data-glance='panel' data-state='{html.escape(g.state)}' style='font-family:system-ui,sans-serif'>"
        f"<div style='display:flex;flex-wrap:wrap'>{''.join(tiles)}</div>{verdict_line}{goal}</div>"
    )
