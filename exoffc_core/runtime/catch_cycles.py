"""Catch cycles: every K gait cycles one at a reduced field level, so the clinician sees what the patient does alone.

Optional, off until the holder turns it on (issue 16, item 5). Each period of K cycles runs, after K − 3
ordinary cycles:

- a **ramp-down** cycle: the field's level ramps from where it is to ``level`` over
  max(``min_ramp_seconds``, 0.9 × the last cycle's duration), so over most of the cycle (at least 1 s on the
  1–3 s cycles of walking);
- the **catch** cycle at ``level``: flagged in the telemetry (``FLAG_CATCH``, so in the recording) and in its
  ``CycleMetrics`` (``catch``), its figures kept in ``CatchCycles.results``;
- a **restoring** cycle: the level ramps back to where it was over ``min_ramp_seconds``.

So one cycle in K is caught (none while the level in force is already at or below the catch level). The
defaults (30 %, abort at 15 mm) come from the simulated leg, default set, adaptive:
at 0 % the leg at 50 % effort leaves the path at the heel-strike cusp late in the ramp-down (peak |d| 20–21 mm
with the 15 mm bound, which aborts every catch; with a 30 mm bound the knee passed its 10 rad/s velocity limit and
the supervisor latched a fault at d = 12.7 mm). At 30 % the catch cycles of a patient at 50 % effort run at RMS
|d| 2.0–4.2 mm, peak 8.3–9.4 mm, and of a passive one at RMS 4.3–5.1 mm, peak 10–12 mm (docs/loop.md).

A |d| past ``abort_d`` (or a non-finite d) during the ramp-down or the catch aborts it: the level goes back over
``ABORT_RAMP_S`` and the reason is logged. The ramp-down, catch and restoring cycles are left out of the
progression's scoring (``scores``). A level set by hand ends a catch in progress (the holder's level wins); a fault
ends it too. On hardware only with ``on_hardware``.
"""

from __future__ import annotations

import dataclasses
import math

from pydantic import BaseModel, ConfigDict, Field

from exoffc_core.runtime.metrics import CycleMetrics

ABORT_RAMP_S = 0.25
"""[s] the ramp back to the level in force after an aborted catch (fast, but not a torque step)."""
STATUS_RESULTS = 20
"""Catch cycles the status carries (the event log has them all)."""


class CatchSettings(BaseModel):
    """How often, how low and how safely catch cycles run (SI; levels as fractions in [0, 1])."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    every: int = Field(10, ge=4, le=1000, description="K: one catch cycle every K cycles (≥ 4: ramp, catch, restore)")
    level: float = Field(0.3, ge=0.0, le=1.0, description="the field level during a catch cycle")
    abort_d: float = Field(0.015, gt=0.0, le=0.2, description="|d| over this [m] during a catch: abort and restore")
    min_ramp_seconds: float = Field(1.0, ge=0.5, le=5.0, description="the shortest ramp down or back up [s]")
    on_hardware: bool = Field(False, description="allowed against real hardware (off: simulation only)")


PHASES = ("ordinary", "ramping_down", "catch", "restoring")
"""Where in its period of K cycles a catch schedule is."""


@dataclasses.dataclass(frozen=True)
class LevelChange:
    """A ramp of the field's level the schedule asks of the loop, and why."""

    level: float
    seconds: float
    reason: str

    def event(self, cycle: int) -> dict:
        """The event log's detail."""
        return {"cycle": cycle, "level": self.level, "ramp_s": self.seconds, "reason": self.reason}


class CatchStatus(BaseModel):
    """What the loop's status tells of catch cycles that are on."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    settings: CatchSettings
    phase: str
    cycles_to_next: int
    """Ordinary cycles before the next ramp-down (0 while a catch is under way)."""
    base_level: float
    """The level a catch under way returns to (the level in force otherwise)."""
    results: tuple[dict, ...]
    """The last catch cycles (cycle, RMS and peak |d| [m], field level, aborted), oldest first."""


@dataclasses.dataclass
class CatchCycles:
    """The schedule's state; ``after_cycle`` and ``during_tick`` are all that move it, apart from ``end``."""

    settings: CatchSettings
    phase: str = "ordinary"
    ordinary: int = 0
    """Ordinary cycles since the last restore (or the start)."""
    base_level: float = 1.0
    """The level to return to, captured when a ramp-down starts."""
    catch_cycle: int = -1
    """Index of the cycle being caught (−1: none yet)."""
    aborted: bool = False
    results: list[dict] = dataclasses.field(default_factory=list)

    @property
    def active(self) -> bool:
        """A catch is under way (ramping down, catching or restoring): the level in force is not the base."""
        return self.phase != "ordinary"

    @property
    def watching(self) -> bool:
        """|d| is watched for the abort bound (the ramp-down and the catch)."""
        return self.phase in ("ramping_down", "catch")

    def scores(self) -> bool:
        """Whether the cycle that is ending counts for the progression (only ordinary cycles do)."""
        return self.phase == "ordinary"

    def after_cycle(self, m: CycleMetrics, level_now: float) -> tuple[LevelChange | None, bool]:
        """A cycle ended (``level_now``: the field level in force after the progression's step, if any).

        Returns the ramp to start, if any, and whether the cycle now begun is the catch cycle.
        """
        s = self.settings
        if self.phase == "ordinary":
            self.ordinary += 1
            if self.ordinary >= s.every - 3:
                if s.level >= level_now:  # the level in force is already at or below the catch's: no catch, a period
                    self.ordinary = 0  # later it is looked at again
                    return None, False
                self.phase, self.base_level, self.aborted = "ramping_down", level_now, False
                seconds = max(s.min_ramp_seconds, 0.9 * m.duration) if math.isfinite(m.duration) else s.min_ramp_seconds
                return LevelChange(s.level, seconds, f"catch cycle next: ramp down to {100 * s.level:.0f} %"), False
            return None, False
        if self.phase == "ramping_down":
            self.phase, self.catch_cycle = "catch", m.cycle + 1
            return None, True
        if self.phase == "catch":
            self._result(m)
            self.phase = "restoring"
            back = LevelChange(self.base_level, s.min_ramp_seconds, "catch cycle over: back to the level in force")
            return back, False
        if self.aborted and m.cycle == self.catch_cycle:
            self._result(m)  # a catch aborted in its cycle: its figures, as far as it went
        self.phase, self.ordinary = "ordinary", 0  # the restoring cycle (or the aborted one) ended
        return None, False

    def during_tick(self, d: float) -> LevelChange | None:
        """Watch |d| during the ramp-down and the catch: past ``abort_d`` the catch is aborted."""
        if not self.watching or abs(d) <= self.settings.abort_d:
            return None
        if self.phase == "ramping_down":
            self.results.append({"cycle": None, "rms_abs_d": math.nan, "peak_abs_d": math.nan,
                                 "field_level": math.nan, "aborted": True})  # fmt: skip
        self.phase, self.aborted = "restoring", True
        what = f"|d| {abs(d) * 1e3:.1f} mm" if math.isfinite(d) else "d not finite"
        return LevelChange(self.base_level, ABORT_RAMP_S,
                           f"catch aborted: {what} past the bound {self.settings.abort_d * 1e3:.0f} mm")  # fmt: skip

    def _result(self, m: CycleMetrics) -> None:
        self.results.append({"cycle": m.cycle, "rms_abs_d": m.rms_abs_d, "peak_abs_d": m.peak_abs_d,
                             "field_level": m.field_level, "aborted": self.aborted})  # fmt: skip

    def end(self) -> float | None:
        """Stop where it is (a level set by hand, a fault, Stop): the level to go back to if a catch was under
        way (None if not); the next catch comes a whole period later."""
        back = self.base_level if self.active else None
        self.phase, self.ordinary = "ordinary", 0
        return back

    def status(self) -> CatchStatus:
        """Its state for the loop's status."""
        s = self.settings
        return CatchStatus(
            settings=s,
            phase=self.phase,
            cycles_to_next=max(0, s.every - 3 - self.ordinary) if self.phase == "ordinary" else 0,
            base_level=self.base_level,
            results=tuple(self.results[-STATUS_RESULTS:]),
        )
