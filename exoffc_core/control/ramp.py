"""Ramps: a change of gains or of an assistance level reaches the leg over a set time, never as a step.

A clinician's edit made while the leg walks must not jerk it. ``LevelRamp`` moves a level in
[0, 1] linearly to its target; ``GainRamp`` moves a gain set:

- when the exponent n stays the same, every continuous gain (D_t, K_ft, K_dt, K_dn, D_n, the
  curvature cap) is interpolated linearly, so the field is that of one real gain set at each tick
  (``effective``); a new target during a ramp starts a new ramp from the set in force now, so
  the gains stay continuous however often they are edited;
- when n changes, or the timing (constant speed ↔ the natural profile c(σ)), no gain set lies between the two, so
  the field *force* is blended:
  F = (1 − α) F(old) + α F(new) (``blend``), F(new) with the target's n and D_n and the other
  continuous gains interpolated as above; what the law uses outside the force (c = K_ft / K_dt in the reference
  rates and the adaptation error, the curvature cap, D_t in force) moves continuously too; for a timing change the
  law blends the two target speeds, c = (1 − α) c(old) + α c(new), and their slopes. Between two natural sets the
  cadence is interpolated with the other continuous gains.
  Another change during such a ramp is refused (the caller says why) rather than jump.

The adaptation gains of the target apply at once: they change a rate, not a force.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from exoffc_core.control.gains import FieldGains
from exoffc_core.errors import InvalidParameter

CONTINUOUS_GAINS = (
    "tunnel_half_width",
    "tangential_push",
    "tangential_damping",
    "normal_damping",
    "normal_scale",
    "curvature_cap",
)
"""Gains interpolated linearly during a ramp (``FieldGains`` field names)."""


def interpolate_gains(start: FieldGains, target: FieldGains, alpha: float, blend_n: bool = False) -> FieldGains:
    """The gain set a fraction ``alpha`` in [0, 1] of the way from ``start`` to ``target`` (same n).

    Every value lies between its two ends, so each bound ``FieldGains`` checks still holds; the
    result carries the target's name, n, adaptation gains and study. ``blend_n``: the two n may
    differ (the set of an n change's ramp, whose force is blended with the old set's); D_n is then
    the target's, since a D_n between two sets of different n gives a normal stiffness that belongs
    to neither (orders of magnitude above both near the old end).
    """
    if start.normal_exponent != target.normal_exponent and not blend_n:
        raise InvalidParameter("gain sets with different n cannot be interpolated: blend their forces")
    a = min(max(alpha, 0.0), 1.0)
    names = [k for k in CONTINUOUS_GAINS if not (blend_n and k == "normal_scale")]
    if start.cadence is not None and target.cadence is not None:
        names.append("cadence")  # natural timing on both sides: the cadence moves too
    change = {k: (1.0 - a) * getattr(start, k) + a * getattr(target, k) for k in names}
    return target.model_copy(update=change)


def level_rate(value, target, time: float):
    """The rate [1/s] a level moves at from ``value`` to ``target`` so that the change takes ``time`` [s], whatever
    its size (0 when there is nothing to move). Floats or arrays (``batch.loop``'s levels, one per leg)."""
    if isinstance(value, np.ndarray) or isinstance(target, np.ndarray):
        span = np.abs(np.subtract(target, value))
        return np.where(span > 0, span / time, 0.0)
    span = abs(target - value)
    return span / time if span > 0 else 0.0


def level_step(value, target, rate, dt: float):
    """A level one step of ``dt`` [s] closer to ``target`` at ``rate`` [1/s], landing on it at the last step.
    Floats or arrays: the same arithmetic, so a batched leg's level is the single-leg loop's to the bit."""
    step = rate * dt
    if isinstance(value, np.ndarray):
        near = np.abs(target - value) <= step
        return np.where(near, target, np.where(target > value, value + step, value - step))
    if abs(target - value) <= step:
        return target
    return value + step if target > value else value - step


@dataclasses.dataclass
class LevelRamp:
    """A level in [0, 1] moving linearly to ``target``; every change takes ``time`` [s], whatever its size."""

    value: float
    target: float
    time: float = 1.0
    """[s] each change takes (the ramp issue's "at least 1 s": a level spans at most 1, so no faster than 1 per s)."""
    _rate: float = 0.0

    def set(self, target: float) -> None:
        """Aim at ``target`` from the value in force now."""
        self._rate = level_rate(self.value, target, self.time)
        self.target = target

    def advance(self, dt: float) -> float:
        """Step by ``dt`` [s]; returns the new value."""
        if self.value != self.target:
            self.value = level_step(self.value, self.target, self._rate, dt)
        return self.value

    @property
    def ramping(self) -> bool:
        return self.value != self.target


@dataclasses.dataclass
class GainRamp:
    """The move from one gain set to another over ``duration`` [s]."""

    start: FieldGains
    target: FieldGains
    duration: float
    elapsed: float = 0.0
    _effective: tuple[float, FieldGains] | None = dataclasses.field(default=None, compare=False, repr=False)

    @property
    def alpha(self) -> float:
        """Fraction of the way done, in [0, 1]."""
        return 1.0 if self.duration <= 0.0 else min(1.0, self.elapsed / self.duration)

    @property
    def done(self) -> bool:
        return self.alpha >= 1.0

    @property
    def blends_forces(self) -> bool:
        """True when n changes or the timing does (constant speed ↔ natural), so the forces of the two sets are
        blended (no set lies between); for a timing change the law blends the target speed c(σ) as well."""
        return (self.start.normal_exponent != self.target.normal_exponent
                or self.start.natural_timing != self.target.natural_timing)  # fmt: skip

    def effective(self) -> FieldGains:
        """The set in force now: the continuous gains interpolated (for an n change, with the target's n: the
        set whose force weighs ``alpha`` in the blend).

        Built once per step (the control law and the telemetry both ask for it every tick).
        """
        if self._effective is None or self._effective[0] != self.elapsed:
            g = interpolate_gains(self.start, self.target, self.alpha, blend_n=self.blends_forces)
            self._effective = (self.elapsed, g)
        return self._effective[1]

    def advance(self, dt: float) -> None:
        self.elapsed += dt

    def retarget(self, target: FieldGains) -> GainRamp:
        """A new ramp to ``target`` from the gains in force now (refused mid-way through an n or timing change)."""
        if self.blends_forces and not self.done:
            start, end = self.start, self.target
            what = (
                f"n is still ramping from {start.normal_exponent} to {end.normal_exponent}"
                if start.normal_exponent != end.normal_exponent
                else f"the timing is still ramping to {'natural' if end.natural_timing else 'constant speed'}"
            )
            raise InvalidParameter(
                f"{what} ({(1 - self.alpha) * self.duration:.1f} s left): change the gains again after it"
            )  # fmt: skip
        return GainRamp(self.effective(), target, self.duration)
