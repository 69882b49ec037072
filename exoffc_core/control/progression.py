"""Progressive assistance: the field's level steps down while the patient tracks on target, and back up when not.

An assistance mode the clinician turns on per session (issue 16, item 4), and a schedule a population study can
vary (``batch.loop``, ``studies.sweep``). After every completed gait cycle
``Progression.after_cycle`` judges the cycle against two targets, per-cycle RMS |d| and peak |d| (not the share of
the cycle in the tunnel, which is 100 % at D_t = 5 cm for any patient who walks at all):

- **on target** N cycles in a row (default 5): the field's level steps down by ``step`` (5 points), never below
  ``floor`` (20 %); the count restarts, so at most one step down per N cycles;
- **off target** M cycles in a row (default 2): the level steps back up by ``step``, never above ``ceiling``;
- **a cycle whose peak |d| passes ``safety_peak``**: straight back up by a step, whatever the counts;
- after a step down, ``settle_cycles`` cycles (2) are not judged (the 1 s ramp and the leg's response to it), after
  a step up ``settle_after_up`` (10): a leg that drifted off target takes that long to come back, and judging it
  sooner climbs several steps at once; the safety bound still acts at once;
- **memory:** a level that failed (off target there, or past the safety bound) is not stepped down to again until
  the patient has been on target ``retry_after`` × N cycles in a row just above it; then it is tried once more.
  Without it a patient of constant effort sees the level walk down to where they fail and climb several steps
  while the leg recovers, over and over; with it the level settles within one step of the lowest that works.

Only the field's level moves. The compensation stays at 100 % and yields through forgetting (formulation
§Extension 2; a compensation level below 100 % freezes adaptation). D_t is left alone: the push is gated by φ, so a
wider tunnel is not less assistance in this law. Each change is a ``Step`` with its reason; the loop ramps the level
to it (``ramp_seconds``) and writes it to the event log.

The floor's default equals the adaptation's ``freeze_below_assistance`` (20 %): below it adaptation would hold.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

from pydantic import BaseModel, ConfigDict, Field, model_validator


class CycleFigures(Protocol):
    """What the rule reads of a completed cycle (``runtime.metrics.CycleMetrics``, or a batched leg's cycle)."""

    @property
    def cycle(self) -> int: ...
    @property
    def rms_abs_d(self) -> float: ...
    @property
    def peak_abs_d(self) -> float: ...


class ProgressionSettings(BaseModel):
    """The targets and steps of progressive assistance (SI; levels as fractions in [0, 1])."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    rms_target: float = Field(0.004, gt=0.0, le=0.05, description="on target: per-cycle RMS |d| at most this [m]")
    peak_target: float = Field(0.010, gt=0.0, le=0.1, description="on target: per-cycle peak |d| at most this [m]")
    cycles_on_target: int = Field(5, ge=1, le=100, description="N: cycles on target in a row before a step down")
    cycles_off_target: int = Field(2, ge=1, le=100, description="M: cycles off target in a row before a step up")
    step: float = Field(0.05, gt=0.0, le=0.5, description="the field level's step (0.05: 5 points)")
    floor: float = Field(0.2, ge=0.0, le=1.0, description="the lowest field level the progression sets")
    ceiling: float = Field(1.0, ge=0.0, le=1.0, description="the highest field level the progression sets")
    safety_peak: float = Field(0.03, gt=0.0, le=0.2, description="a cycle with peak |d| over this [m] steps up at once")
    settle_cycles: int = Field(2, ge=0, le=50, description="cycles after a step down that are not judged")
    settle_after_up: int = Field(10, ge=0, le=50, description="cycles after a step up that are not judged")
    retry_after: int = Field(10, ge=1, le=100, description="a failed level is tried again after this × N on target")
    on_hardware: bool = Field(False, description="allowed against real hardware (off: simulation only)")

    @model_validator(mode="after")
    def _check(self) -> ProgressionSettings:
        if self.floor > self.ceiling:
            raise ValueError(f"floor ({self.floor}) must not exceed ceiling ({self.ceiling})")
        if self.safety_peak <= self.peak_target:
            raise ValueError(f"safety_peak ({self.safety_peak} m) must exceed peak_target ({self.peak_target} m)")
        return self


class ProgressionStatus(BaseModel):
    """What the loop's status tells of a progression that is on."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    settings: ProgressionSettings
    level: float
    """The field level it is at [0, 1]."""
    paused: bool
    on_count: int
    off_count: int
    steps: tuple[dict, ...]
    """The last steps (``Step.event``), oldest first (at most ``STATUS_STEPS``)."""


STATUS_STEPS = 50
"""Steps the status carries (the event log has them all)."""


@dataclasses.dataclass(frozen=True)
class Step:
    """One change of the field's level and why."""

    cycle: int
    level: float
    """The new field level, in [floor, ceiling]."""
    previous: float
    reason: str

    def event(self) -> dict:
        """The event log's detail for this step."""
        return {"cycle": self.cycle, "level": self.level, "previous": self.previous, "reason": self.reason}


@dataclasses.dataclass
class Progression:
    """The progression's state: the level it sets and its counts. ``after_cycle`` is all that changes it, apart from
    an override (``override``) and a pause."""

    settings: ProgressionSettings
    level: float
    """The field level in force (the progression's, or the holder's after an override)."""
    paused: bool = False
    on_count: int = 0
    off_count: int = 0
    settling: int = 0
    """Cycles still not judged since the last step."""
    failed: float | None = None
    """The lowest level that failed and is not to be stepped down to yet (None: none)."""
    streak: int = 0
    """Cycles on target in a row (for ``retry_after``)."""
    steps: list[Step] = dataclasses.field(default_factory=list)
    """Every change so far, in order (the session's assistance trajectory)."""

    def __post_init__(self) -> None:
        s = self.settings
        self.level = min(max(self.level, s.floor), s.ceiling)

    @staticmethod
    def on_target(m: CycleFigures, s: ProgressionSettings) -> bool:
        """Whether a cycle meets both targets (a NaN figure, a cycle that lost the path, is off target)."""
        return m.rms_abs_d <= s.rms_target and m.peak_abs_d <= s.peak_target

    def after_cycle(self, m: CycleFigures) -> Step | None:
        """Judge a completed cycle; the step to take, if any (the module docstring gives the rule)."""
        if self.paused:
            return None
        s = self.settings
        if not m.peak_abs_d <= s.safety_peak:  # NaN included
            return self._up(m.cycle, f"peak |d| {m.peak_abs_d * 1e3:.1f} mm over the safety bound "
                            f"{s.safety_peak * 1e3:.0f} mm")  # fmt: skip
        if self.settling > 0:
            self.settling -= 1
            return None
        if self.on_target(m, s):
            self.on_count, self.off_count, self.streak = self.on_count + 1, 0, self.streak + 1
            if self.failed is not None and self.streak >= s.retry_after * s.cycles_on_target:
                self.failed = None  # on target long enough just above it: the failed level is tried again
            if self.on_count >= s.cycles_on_target:
                self.on_count = 0
                target = self.level - s.step
                if self.failed is not None and target <= self.failed + 1e-9:
                    return None
                return self._move(m.cycle, target, f"{s.cycles_on_target} cycles on target (RMS |d| "
                                  f"≤ {s.rms_target * 1e3:g} mm, peak ≤ {s.peak_target * 1e3:g} mm)")  # fmt: skip
            return None
        self.off_count, self.on_count, self.streak = self.off_count + 1, 0, 0
        if self.off_count >= s.cycles_off_target:
            return self._up(m.cycle, f"{s.cycles_off_target} cycles off target (RMS |d| {m.rms_abs_d * 1e3:.1f} mm, "
                            f"peak {m.peak_abs_d * 1e3:.1f} mm)")  # fmt: skip
        return None

    def _up(self, cycle: int, reason: str) -> Step | None:
        # A step up: the level it leaves failed.
        self.failed = self.level if self.failed is None else min(self.failed, self.level)
        self.on_count = self.off_count = self.streak = 0
        return self._move(cycle, self.level + self.settings.step, reason)

    def _move(self, cycle: int, level: float, reason: str) -> Step | None:
        s = self.settings
        new = round(min(max(level, s.floor), s.ceiling), 9)
        if new == self.level:
            return None
        step = Step(cycle, new, self.level, reason)
        self.settling = self.settings.settle_after_up if new > self.level else self.settings.settle_cycles
        self.level = new
        self.steps.append(step)
        return step

    def status(self) -> ProgressionStatus:
        """Its state for the loop's status."""
        return ProgressionStatus(
            settings=self.settings,
            level=self.level,
            paused=self.paused,
            on_count=self.on_count,
            off_count=self.off_count,
            steps=tuple(s.event() for s in self.steps[-STATUS_STEPS:]),
        )

    def retune(self, settings: ProgressionSettings) -> None:
        """New targets and steps: the progression goes on under them from its level (brought inside the new
        floor and ceiling), its counts restarted, its history kept."""
        self.settings = settings
        self.level = min(max(self.level, settings.floor), settings.ceiling)
        self.on_count = self.off_count = self.streak = 0
        self.settling = min(self.settling, max(settings.settle_cycles, settings.settle_after_up))

    def override(self, level: float) -> None:
        """The holder set the field level by hand: the progression goes on from it (counts restarted)."""
        self.level, self.on_count, self.off_count, self.streak, self.failed = level, 0, 0, 0, None

    def hold_for_fault(self, clinician_level: float) -> None:
        """A fault latched: the progression pauses, and the session goes on (re-armed) at the clinician's level, not
        the progression's (the single-leg loop and the batched loop both call this)."""
        self.paused = True
        self.override(clinician_level)
