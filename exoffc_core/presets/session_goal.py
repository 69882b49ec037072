"""A patient's session goal: how many steps, or how long, a session aims at (a preset's ``session_goal`` block).

The goal is the clinician's, for the screens (the at-a-glance panel and the patient's screen): the control loop
never reads it. A step is half a gait cycle of the leg (one step of each leg per cycle), so steps = 2 × cycles.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

GOAL_KINDS = ("none", "steps", "time")
"""No goal, a number of steps, or a walking time."""
MAX_GOAL_STEPS = 100_000
MAX_GOAL_TIME_S = 4 * 3600.0


class SessionGoal(BaseModel):
    """The session's goal (SI: the time in seconds; the dashboard shows minutes)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    kind: Literal["none", "steps", "time"] = Field("none", description="what the goal counts: nothing, steps, time")
    steps: int = Field(1000, ge=1, le=MAX_GOAL_STEPS, description="the goal in steps (2 steps per gait cycle)")
    time_s: float = Field(1200.0, gt=0.0, le=MAX_GOAL_TIME_S, description="the goal in session time [s]")

    def progress(self, steps: int, session_time_s: float) -> float | None:
        """The fraction of the goal reached, in [0, 1] (None: no goal)."""
        if self.kind == "steps":
            return min(1.0, max(0.0, steps / self.steps))
        if self.kind == "time":
            return min(1.0, max(0.0, session_time_s / self.time_s))
        return None

    def describe(self) -> str:
        """The goal in the screens' words ("1000 steps", "20 min", "no goal")."""
        if self.kind == "steps":
            return f"{self.steps} steps"
        if self.kind == "time":
            return f"{self.time_s / 60.0:g} min"
        return "no goal"
