"""The session goal as the dashboard holds it: set by the browser holding control, saved with the preset.

The goal is for the screens only (``exoffc_core.presets.session_goal``): it is not a loop command, so it lives
here and not in the loop. Edits are validated by the ``SessionGoal`` model; a refused edit changes nothing.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

from pydantic import ValidationError

from exoffc_app.logic.session import Outcome, Session
from exoffc_app.logic.settings import explain
from exoffc_core.presets.session_goal import GOAL_KINDS, SessionGoal

GOAL_LABELS = {"none": "none", "steps": "steps", "time": "time [min]"}
"""Dropdown label of each goal kind (``GOAL_KINDS``)."""
KIND_BY_LABEL = {v: k for k, v in GOAL_LABELS.items()}


@dataclasses.dataclass(frozen=True)
class GoalInput:
    """One input of the goal in the Session tab: its label (with unit) and the ``SessionGoal`` field it edits."""

    key: str
    label: str
    field: str
    factor: float = 1.0
    """GUI value × factor = the field's value (minutes → seconds)."""


GOAL_INPUTS = (
    GoalInput("goal_kind", "Session goal", "kind"),
    GoalInput("goal_steps", "Goal: steps [steps]", "steps"),
    GoalInput("goal_minutes", "Goal: time [min]", "time_s", 60.0),
)
GOAL_BY_KEY = {g.key: g for g in GOAL_INPUTS}


class GoalState:
    """The session's goal, shared by every browser; ``revision`` is bumped when it changes (panels resync)."""

    def __init__(self, session: Session, goal: SessionGoal | None = None) -> None:
        self.session = session
        self._goal = goal if goal is not None else SessionGoal()
        self._lock = threading.Lock()
        self.revision = 0

    @property
    def goal(self) -> SessionGoal:
        return self._goal

    def display(self, key: str) -> Any:
        """The value of input ``key`` in GUI units."""
        g = GOAL_BY_KEY[key]
        value = getattr(self._goal, g.field)
        if g.field == "kind":
            return GOAL_LABELS[value]
        return value / g.factor if g.factor != 1.0 else float(value)

    def edit(self, client_id: int, key: str, value: Any) -> Outcome:
        """Set one field from ``client_id`` (the holder of control only); a refused value changes nothing."""
        if not self.session.can_edit(client_id):
            return Outcome(False, "read-only: take control to change the session goal")
        g = GOAL_BY_KEY.get(key)
        if g is None:
            return Outcome(False, f"no goal input {key!r}")
        if g.field == "kind":
            new: Any = KIND_BY_LABEL.get(str(value), str(value))
            if new not in GOAL_KINDS:
                return Outcome(False, f"session goal: one of {', '.join(GOAL_LABELS.values())}, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            return Outcome(False, f"{g.label}: a number, got {value!r}")
        elif g.field == "steps":
            if value != round(value):
                return Outcome(False, f"{g.label}: a whole number, got {value!r}")
            new = int(round(value))
        else:
            new = float(value) * g.factor
        with self._lock:
            try:
                goal = SessionGoal.model_validate({**self._goal.model_dump(), g.field: new})
            except ValidationError as exc:
                return Outcome(False, f"{g.label}: {explain(exc)}")
            self._goal = goal
            self.revision += 1
        return Outcome(True, f"session goal: {goal.describe()}")

    def set(self, goal: SessionGoal) -> None:
        """The goal of a loaded preset."""
        with self._lock:
            self._goal = goal
            self.revision += 1
