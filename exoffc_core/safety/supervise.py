"""Safety supervisor: the one explicit step sensors → controller → ``supervise`` → actuators.

``supervise`` is pure and serves any number of legs: q, q̇ and τ_cmd have shape (..., 2) (hip, knee),
so one call serves one leg, shape (2,), or a batch, shape (N, 2) (one supervisor for both loops,
the single-leg and the batched). Its per-leg arithmetic is compiled (``supervise_kernel``: a loop
over legs); the verdict and the fault events are assembled here. It returns the torque to send
and the faults it found; it never clips silently and never raises in the loop. It fails closed:
zero torque.

Checks, in order (signs from ``conventions``: τ_j > 0 drives q_j up):

1. non-finite q, q̇, τ_measured or τ_cmd, or |τ_measured| above twice the torque limit (no working
   sensor's reading: IMPLAUSIBLE_STATE); a lost link (t − t_valid > ``lost_after``: max(the watchdog time, a
   device's declared state gap)); STOP, device stop, device fault → zero torque, latched (checked armed or
   not);
2. disarmed or any fault latched → zero torque; a late state (t − t_valid past the watchdog time, max(3 T,
   10 ms by default), but not lost) → zero torque, ``STALE`` reported, nothing latched;
3. q outside [q_min, q_max] (protective stop) or |q̇| > velocity limit → zero torque, latched;
4. within ``rom_margin`` of a joint limit, that joint's torque pushing further out is removed;
5. |τ_j| clipped to the torque limit;
6. arming ramp: τ scaled by min(1, (t − t_arm) / 0.5 s);
7. rate limit |τ_j − τ_j,prev| ≤ rate_j · T; then the torque limit and the ROM band once more.

Steps 4, 5 and 7 (and step 2's ``STALE``) are reported (``TORQUE_LIMIT``, ``RATE_LIMIT``, ``ROM_NEAR``) and freeze
adaptation (``saturated``); they do not latch. The ramp sits before the rate limit so that the
limit compares the torque actually sent with the one sent before (scaling after it would drag
the ramp below its own slope). Step 7's second pass keeps two promises whatever ``last_tau``
was: a lowered torque limit applies at once, and no torque in the band ever pushes outward
(the rate limiter alone would let an outward torque decay over several ticks). Zero torque for
a fault skips the rate limit: stopping is immediate.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Annotated, Any, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

from exoffc_core.errors import InvalidParameter
from exoffc_core.safety.supervise_kernel import (
    BAD_Q,
    BAD_TAU,
    BAND_LOW,
    BITS,
    MEASURED_TORQUE_FACTOR,
    PAST_LOW,
    supervise_legs,
)

ARM_RAMP_S = 0.5
"""[s] arming ramps the torque in from zero over this time; adaptation is held until it ends."""
WATCHDOG_PERIODS = 3
WATCHDOG_MIN_S = 0.010
"""The watchdog fires after no valid state frame for max(WATCHDOG_PERIODS · T, WATCHDOG_MIN_S) [s] (the floor
is ``SafetyLimits.watchdog_min_s``, this by default)."""
JOINTS = ("hip", "knee")


class Fault(enum.IntFlag):
    """What the supervisor found in one tick (bits; a batch carries them as an int array)."""

    NONE = 0
    NONFINITE_STATE = enum.auto()
    NONFINITE_COMMAND = enum.auto()
    TORQUE_LIMIT = enum.auto()
    RATE_LIMIT = enum.auto()
    ROM_NEAR = enum.auto()
    ROM_PAST = enum.auto()
    VELOCITY = enum.auto()
    WATCHDOG = enum.auto()
    STOP = enum.auto()
    DEVICE_STOP = enum.auto()
    DEVICE_FAULT = enum.auto()
    STALE = enum.auto()
    """The last valid state is older than the watchdog time but not yet lost (a device that declares gaps up to
    its ``state_gap``): zero torque this tick, nothing latched."""
    IMPLAUSIBLE_STATE = enum.auto()
    """A finite reading no working sensor gives: a measured torque above ``MEASURED_TORQUE_FACTOR`` (2) times the
    joint's torque limit. Latched, as a non-finite one is."""
    LOOP_STALL = enum.auto()
    """The loop's own tick started later than the watchdog time after the one before (a stalled host, not a late
    device): logged by a loop on a device plant, never set by the supervisor's core, never latched."""


LATCHING: frozenset[Fault] = frozenset(
    {Fault.NONFINITE_STATE, Fault.NONFINITE_COMMAND, Fault.ROM_PAST, Fault.VELOCITY, Fault.WATCHDOG,
     Fault.STOP, Fault.DEVICE_STOP, Fault.DEVICE_FAULT, Fault.IMPLAUSIBLE_STATE}
)  # fmt: skip
"""Faults that hold (zero torque, disarmed) until ``reset``, then ``arm``."""
REPORTED: frozenset[Fault] = frozenset({Fault.TORQUE_LIMIT, Fault.RATE_LIMIT, Fault.ROM_NEAR, Fault.STALE})
"""Limits engaged or a late state: reported and adaptation frozen, not latched (STALE also zeroes the torque)."""


def fault_names(faults: int) -> str:
    """``"STOP|WATCHDOG"`` for a Fault value (``"NONE"`` for none)."""
    return "|".join(m.name for m in Fault(int(faults)) if m.name) or "NONE"


Positive = Annotated[float, Field(gt=0.0)]


class _Arrays(NamedTuple):
    tau: np.ndarray
    rate: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    band_lo: np.ndarray
    band_hi: np.ndarray
    velocity: np.ndarray


class SafetyLimits(BaseModel):
    """Per-joint safety limits, (hip, knee) pairs.

    Built directly or with ``replace``, bad values raise ``InvalidParameter`` naming the field; nested in a
    preset, pydantic's ``ValidationError`` as for the other models.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    torque_limit: tuple[Positive, Positive] = Field((100.0, 100.0), description="|τ_j| ≤ this [N·m]")
    torque_rate_limit: tuple[Positive, Positive] = Field(
        (10000.0, 4000.0), description="|τ_j − τ_j,prev| ≤ this · T [N·m/s]"
    )
    q_min: tuple[float, float] = Field(
        (math.radians(100.0), 0.0), description="lower joint limits (q1, q2) [rad] (knee: full extension)"
    )
    q_max: tuple[float, float] = Field(
        (math.radians(260.0), math.radians(110.0)), description="upper joint limits (q1, q2) [rad]"
    )
    rom_margin: Positive = Field(
        math.radians(5.0), description="band inside each joint limit where outward torque is removed [rad]"
    )
    velocity_limit: tuple[Positive, Positive] = Field((6.0, 10.0), description="|q̇_j| ≤ this [rad/s]")
    watchdog_min_s: float = Field(
        WATCHDOG_MIN_S, ge=0.002, le=0.5,
        description="the watchdog's floor [s]: no valid state frame for max(3 T, this) is a fault "
        "(a link with more latency, or a host that is not real-time, needs more)",
    )  # fmt: skip
    _arrays: _Arrays = PrivateAttr()

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise InvalidParameter(f"SafetyLimits: {_explain(exc)}") from None

    @model_validator(mode="after")
    def _check(self) -> SafetyLimits:
        for j, name in enumerate(JOINTS):
            lo, hi = self.q_min[j], self.q_max[j]
            if not lo < hi:
                raise ValueError(f"q_min[{name}] = {lo!r} rad must be < q_max[{name}] = {hi!r} rad")
            if 2.0 * self.rom_margin >= hi - lo:
                raise ValueError(
                    f"rom_margin = {self.rom_margin!r} rad must be < half the {name} range "
                    f"({(hi - lo) / 2:.4g} rad): the bands at both ends would overlap"
                )
        if self.q_min[1] < 0.0:
            raise ValueError(f"q_min[knee] = {self.q_min[1]!r} rad must be ≥ 0 (q2 is knee flexion, no hyperextension)")
        return self

    def model_post_init(self, context: Any) -> None:
        q_min, q_max, m = np.array(self.q_min), np.array(self.q_max), self.rom_margin
        self._arrays = _Arrays(*(_frozen(x, float) for x in (
            self.torque_limit, self.torque_rate_limit, q_min, q_max, q_min + m, q_max - m,
            self.velocity_limit)))  # fmt: skip

    def __eq__(self, other: object) -> bool:
        # The fields decide; the private arrays derive from them (pydantic would compare those too, and
        # numpy arrays have no truth value).
        if not isinstance(other, SafetyLimits):
            return NotImplemented
        return self.model_dump() == other.model_dump()

    def __hash__(self) -> int:
        return hash(tuple(self.model_dump().items()))

    def replace(self, **change: Any) -> SafetyLimits:
        """A validated copy with some fields changed."""
        return SafetyLimits(**{**self.model_dump(), **change})

    @property
    def arrays(self) -> _Arrays:
        """The limits as the compiled core reads them: read-only float64 arrays (hip, knee) of the torque and
        rate limits, q_min, q_max, the ROM band's edges and the velocity limit."""
        return self._arrays

    def watchdog_timeout(self, period: float) -> float:
        """[s] max(3 T, ``watchdog_min_s``) for a loop period T [s]: longer without a valid state frame is a fault."""
        return max(WATCHDOG_PERIODS * period, self.watchdog_min_s)

    def raised_fields(self, other: SafetyLimits) -> tuple[str, ...]:
        """The fields where ``other`` is less strict than ``self`` (a larger limit, a wider range, a thinner band)."""

        def up(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
            return any(y > x for x, y in zip(a, b))

        raised = {
            "torque_limit": up(self.torque_limit, other.torque_limit),
            "torque_rate_limit": up(self.torque_rate_limit, other.torque_rate_limit),
            "q_min": up(other.q_min, self.q_min),
            "q_max": up(self.q_max, other.q_max),
            "rom_margin": other.rom_margin < self.rom_margin,
            "velocity_limit": up(self.velocity_limit, other.velocity_limit),
            "watchdog_min_s": other.watchdog_min_s > self.watchdog_min_s,
        }
        return tuple(k for k, v in raised.items() if v)

    def raises_any(self, other: SafetyLimits) -> bool:
        """True if any limit of ``other`` is less strict than ``self``'s (the change needs the system disarmed)."""
        return bool(self.raised_fields(other))


def lost_after_time(timeout: float, declared: float | None) -> float:
    """[s] the age of the last valid state at which WATCHDOG latches: the watchdog time ``timeout``, or a device's
    declared gap when longer (None: none declared). Younger than it but older than ``timeout``: STALE."""
    return timeout if declared is None else max(timeout, float(declared))


def _explain(exc: ValidationError) -> str:
    parts = []
    for e in exc.errors():
        where = ".".join(str(x) for x in e["loc"])
        parts.append(f"{where}: {e['msg']} (got {e['input']!r})" if where else e["msg"].removeprefix("Value error, "))
    return "; ".join(parts)


def _frozen(x: Any, dtype: type) -> np.ndarray:
    a: np.ndarray = np.array(x, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, slots=True)
class SupervisorState:
    """The supervisor's state between ticks. One leg: Python scalars and last_tau (2,); a batch: arrays (...)."""

    armed: bool | np.ndarray = False
    arm_time: float | np.ndarray = 0.0
    """[s] time of the last ``arm`` (the ramp starts there)."""
    latched: Fault | np.ndarray = Fault.NONE
    """Latched faults (int array of Fault bits for a batch)."""
    last_tau: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    """[N·m] torque sent last tick, shape (..., 2)."""
    last_faults: Fault | np.ndarray = Fault.NONE
    """Faults of the last tick (an event is logged when a fault rises)."""

    def __post_init__(self) -> None:
        last_tau = _frozen(self.last_tau, float)
        if last_tau.ndim < 1 or last_tau.shape[-1] != 2 or not np.all(np.isfinite(last_tau)):
            raise InvalidParameter(f"last_tau must be finite torques [N·m] of shape (..., 2), got {self.last_tau!r}")
        try:
            fields = [
                np.broadcast_to(np.asarray(v, dtype=d), last_tau.shape[:-1])
                for v, d in (
                    (self.armed, bool),
                    (self.arm_time, float),
                    (self.latched, np.int64),
                    (self.last_faults, np.int64),
                )
            ]
        except (TypeError, ValueError) as exc:
            raise InvalidParameter(f"SupervisorState fields must match last_tau's batch shape: {exc}") from None
        if not np.all(np.isfinite(fields[1])):
            raise InvalidParameter(f"arm_time must be a finite time [s], got {self.arm_time!r}")
        _fill(self, fields[0], fields[1], fields[2], last_tau, fields[3])

    @classmethod
    def initial(cls, batch_shape: tuple[int, ...] = ()) -> SupervisorState:
        """Disarmed, nothing latched, zero torque, for one leg (``()``) or a batch of that shape."""
        return cls(last_tau=np.zeros((*batch_shape, 2)))


@dataclasses.dataclass(frozen=True, slots=True)
class FaultEvent:
    """The log record of a fault raised this tick."""

    time: float
    """[s] monotonic time of the tick."""
    cause: Fault
    joint: int | None
    """0 hip, 1 knee, None for the whole leg."""
    value: float
    """The offending value (q [rad], q̇ [rad/s], τ [N·m], τ̇ [N·m/s], age [s]; 1.0 for a stop bit)."""
    limit: float | None
    quantity: str = ""
    leg: tuple[int, ...] = ()
    """Index into the batch (``()`` for one leg)."""

    def __str__(self) -> str:
        where = f"leg {self.leg} " if self.leg else ""
        joint = "" if self.joint is None else f"{JOINTS[self.joint]} "
        limit = "" if self.limit is None else f" (limit {self.limit:.6g})"
        return f"t={self.time:.6f} s {where}{joint}{self.cause.name}: {self.quantity} = {self.value:.6g}{limit}"


@dataclasses.dataclass(frozen=True, slots=True)
class Verdict:
    """What ``supervise`` decided for one tick (one leg: Python scalars; a batch: arrays of shape (...))."""

    tau: np.ndarray
    """[N·m] torque to send, shape (..., 2), read-only."""
    faults: Fault | np.ndarray
    """This tick's faults (int array of Fault bits for a batch)."""
    latched: Fault | np.ndarray
    saturated: bool | np.ndarray
    """A limit changed the torque (TORQUE_LIMIT, RATE_LIMIT or ROM_NEAR): adaptation holds."""
    adapt_allowed: bool | np.ndarray
    """Armed, nothing latched, not saturated and the arming ramp complete."""
    ramp: float | np.ndarray
    """Arming ramp factor in [0, 1] applied this tick (0 when the torque is zero for a fault or disarm)."""
    state: SupervisorState
    events: tuple[FaultEvent, ...]


@dataclasses.dataclass(frozen=True, slots=True)
class Transition:
    """The result of ``arm``: the new state, or the old one with the reason it was refused."""

    state: SupervisorState
    accepted: bool
    reason: str = ""


@dataclasses.dataclass(frozen=True, slots=True)
class LimitsChange:
    """The result of ``set_limits``: the limits in force and whether the change was taken."""

    limits: SafetyLimits
    accepted: bool
    reason: str = ""


def _fill(s: SupervisorState, armed: Any, arm_time: Any, latched: Any, last_tau: np.ndarray, faults: Any) -> None:
    # One leg keeps Python scalars (and Fault), a batch read-only arrays of its shape.
    values: tuple[Any, ...]
    if last_tau.ndim == 1:
        values = (bool(armed), float(arm_time), _fault(latched), last_tau, _fault(faults))
    else:
        batch = last_tau.shape[:-1]
        values = tuple(_frozen(np.broadcast_to(v, batch), d) for v, d in (
            (armed, bool), (arm_time, float), (latched, np.int64))) + (last_tau, _frozen(faults, np.int64))  # fmt: skip
    for name, v in zip(("armed", "arm_time", "latched", "last_tau", "last_faults"), values):
        object.__setattr__(s, name, v)


def _new_state(armed: Any, arm_time: Any, latched: Any, tau: np.ndarray, faults: Any) -> SupervisorState:
    # supervise's parts are valid by construction: skip __post_init__'s checks on every tick.
    s = object.__new__(SupervisorState)
    _fill(s, armed, arm_time, latched, tau, faults)
    return s


CORE_BITS = np.array([int(Fault[name]) for name in BITS], dtype=np.int64)
"""The Fault values the compiled core sets, in its order (``supervise_kernel.BITS``)."""
_FAULTS: dict[int, Fault] = {}


def _fault(bits: Any) -> Fault:
    # Fault(int) costs microseconds per call; a tick makes four.
    bits = int(bits)
    f = _FAULTS.get(bits)
    if f is None:
        f = _FAULTS[bits] = Fault(bits)
    return f


def _per_leg(x: Any, dtype: type, batch: tuple[int, ...], m: int) -> np.ndarray:
    # One value per leg, flat, contiguous and read-only, as the compiled core reads it (one signature, whoever
    # calls): a scalar for every leg, or an array broadcast to the batch.
    a: np.ndarray = np.asarray(x, dtype=dtype)
    if a.size != m or not a.flags.c_contiguous:
        a = np.ascontiguousarray(np.broadcast_to(a, batch))
    a = a.reshape(m)
    a.flags.writeable = False
    return a


def _per_joint(x: np.ndarray, batch: tuple[int, ...], m: int) -> np.ndarray:
    # (hip, knee) per leg, shape (M, 2) float64, contiguous and read-only.
    if x.shape != (*batch, 2) or x.dtype != np.float64 or not x.flags.c_contiguous:
        x = np.ascontiguousarray(np.broadcast_to(x, (*batch, 2)), dtype=np.float64)
    x = x.reshape(m, 2)
    x.flags.writeable = False
    return x


def supervise(
    q: np.ndarray,
    qd: np.ndarray,
    tau_cmd: np.ndarray,
    t: float | np.ndarray,
    last_valid_state_t: float | np.ndarray,
    state: SupervisorState,
    limits: SafetyLimits,
    period: float,
    stop_requested: bool | np.ndarray = False,
    device_stop: bool | np.ndarray = False,
    device_fault: bool | np.ndarray = False,
    tau_measured: np.ndarray | None = None,
    lost_after: float | None = None,
) -> Verdict:
    """The torque to send this tick and the faults found (module docstring for the order of checks).

    Args:
        q: Joint angles (q1, q2) [rad], shape (..., 2).
        qd: Joint rates [rad/s], shape (..., 2).
        tau_cmd: Controller torque (τ1 hip, τ2 knee) [N·m], shape (..., 2).
        t: Monotonic time of this tick [s], scalar or shape (...).
        last_valid_state_t: Time of the last valid state frame [s], scalar or shape (...).
        state: Supervisor state from the last tick (``SupervisorState.initial()`` at start).
        limits: Safety limits in force.
        period: Loop period T [s] (> 0; not checked here).
        stop_requested: STOP from a dashboard client or the CLI.
        device_stop: The device's own stop bit.
        device_fault: The device reports a fault.
        tau_measured: The torque the actuators report [N·m], shape (..., 2) (None: what was sent last tick);
            not finite, it is a sensor fault (NONFINITE_STATE), as a non-finite q or q̇ is.
        lost_after: [s] how old the last valid state may grow before WATCHDOG latches (None: the watchdog time
            ``limits.watchdog_timeout(period)``). Older than the watchdog time but not than this, the state is
            STALE: zero torque, nothing latched (a device that declares longer gaps in its CONFIG).

    Returns:
        The verdict, with the new state to pass to the next tick.
    """
    L = limits.arrays
    q, qd, tau_cmd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float), np.asarray(tau_cmd, dtype=float)
    batch = q.shape[:-1]
    m = math.prod(batch)
    t = np.asarray(t, dtype=float)
    last_tau = state.last_tau
    measured = np.broadcast_to(last_tau, q.shape) if tau_measured is None else np.asarray(tau_measured, dtype=float)
    latched_in = np.asarray(state.latched, dtype=np.int64)
    timeout = limits.watchdog_timeout(period)
    lost = lost_after_time(timeout, lost_after)

    # What the kernel writes, per leg (flat); reshaped to the batch's shape below.
    tau: np.ndarray = np.empty((m, 2))
    target: np.ndarray = np.empty((m, 2))
    joint: np.ndarray = np.empty((m, 2), np.int64)
    faults: np.ndarray = np.empty(m, np.int64)
    latched: np.ndarray = np.empty(m, np.int64)
    saturated: np.ndarray = np.empty(m, bool)
    adapt: np.ndarray = np.empty(m, bool)
    armed: np.ndarray = np.empty(m, bool)
    ramp: np.ndarray = np.empty(m)
    age: np.ndarray = np.empty(m)
    f, b, j = float, bool, np.int64
    supervise_legs(_per_joint(q, batch, m), _per_joint(qd, batch, m), _per_joint(tau_cmd, batch, m),
                   _per_joint(measured, batch, m),
                   _per_leg(t, f, batch, m), _per_leg(last_valid_state_t, f, batch, m),
                   _per_leg(state.armed, b, batch, m), _per_leg(state.arm_time, f, batch, m),
                   _per_leg(latched_in, j, batch, m), _per_joint(last_tau, batch, m),
                   _per_leg(stop_requested, b, batch, m), _per_leg(device_stop, b, batch, m),
                   _per_leg(device_fault, b, batch, m), L.q_min, L.q_max, L.velocity, L.band_lo, L.band_hi, L.tau,
                   L.rate, float(timeout), lost, float(period), ARM_RAMP_S, CORE_BITS,
                   tau, faults, latched, saturated, adapt, ramp, armed, joint, target, age)  # fmt: skip
    return verdict_of(q, qd, tau_cmd, t, state, limits, period, tau, faults, latched, saturated, adapt, ramp, armed,
                      joint, target, age, tau_measured=measured, lost_after=lost)  # fmt: skip


def verdict_of(q: np.ndarray, qd: np.ndarray, tau_cmd: np.ndarray, t: float | np.ndarray, state: SupervisorState,
               limits: SafetyLimits, period: float, tau: np.ndarray, faults: np.ndarray, latched: np.ndarray,
               saturated: np.ndarray, adapt: np.ndarray, ramp: np.ndarray, armed: np.ndarray, joint: np.ndarray,
               target: np.ndarray, age: np.ndarray, tau_measured: np.ndarray | None = None,
               lost_after: float | None = None) -> Verdict:  # fmt: skip
    """The verdict from what the compiled core wrote for M legs (flat: (M, 2) and (M,) arrays), in the batch's
    shape (that of q without its last axis), with the events of the faults that rose (``tau_measured``: the
    torque the actuators reported, for a sensor fault's event; None: the torque sent last tick; ``lost_after``:
    the watchdog's latching age, ``supervise``'s)."""
    batch = np.shape(q)[:-1]
    tau = tau.reshape(*batch, 2)
    tau.setflags(write=False)
    faults, latched, saturated, adapt, ramp, armed = (x.reshape(batch) for x in (faults, latched, saturated, adapt,
                                                                                   ramp, armed))  # fmt: skip
    latched_in = np.asarray(state.latched, dtype=np.int64)
    new = faults & ~(np.asarray(state.last_faults, dtype=np.int64) | latched_in)
    events: tuple[FaultEvent, ...] = ()
    if new.any():
        events = fault_events(new, np.asarray(t, dtype=float), q, qd, tau_cmd, limits, period, state.last_tau,
                              joint.reshape(*batch, 2), target.reshape(*batch, 2), age.reshape(batch),
                              tau_measured=tau_measured, lost_after=lost_after)  # fmt: skip
    if tau.ndim == 1:
        return _one_leg(tau, faults, latched, saturated, adapt, ramp, armed, state, events)
    return Verdict(
        tau, _frozen(faults, np.int64), _frozen(latched, np.int64), _frozen(saturated, bool), _frozen(adapt, bool),
        _frozen(ramp, float), _new_state(armed, state.arm_time, latched, tau, faults), events,
    )  # fmt: skip


def fault_events(new: np.ndarray, t: np.ndarray, q: np.ndarray, qd: np.ndarray, tau_cmd: np.ndarray,
                 limits: SafetyLimits, period: float, last_tau: np.ndarray, joint: np.ndarray, target: np.ndarray,
                 age: np.ndarray, tau_measured: np.ndarray | None = None,
                 lost_after: float | None = None) -> tuple[FaultEvent, ...]:  # fmt: skip
    """The events of the faults that rose this tick (``new``: their bits per leg), from the compiled core's
    per-joint bits ``joint``, its torque before the rate limit ``target``, the state's age ``age``, the
    measured torque ``tau_measured`` (None: the torque sent last tick) and the watchdog's latching age
    ``lost_after`` [s] (None: the watchdog time)."""
    L = limits.arrays
    timeout = limits.watchdog_timeout(period)
    lost = lost_after_time(timeout, lost_after)

    def hit(fault: Fault | int) -> np.ndarray:
        return (joint & int(fault)) != 0

    per_joint = {
        Fault.NONFINITE_STATE: (
            hit(Fault.NONFINITE_STATE),
            np.where(hit(BAD_Q), q, np.where(hit(BAD_TAU), last_tau if tau_measured is None else tau_measured, qd)),
            None,
            "q, qd or tau_measured",
        ),
        Fault.NONFINITE_COMMAND: (hit(Fault.NONFINITE_COMMAND), tau_cmd, None, "tau_cmd"),
        Fault.IMPLAUSIBLE_STATE: (
            hit(Fault.IMPLAUSIBLE_STATE),
            last_tau if tau_measured is None else tau_measured,
            MEASURED_TORQUE_FACTOR * L.tau,
            "tau_measured [N·m]",
        ),
        Fault.ROM_PAST: (hit(Fault.ROM_PAST), q, np.where(hit(PAST_LOW), L.q_min, L.q_max), "q [rad]"),
        Fault.VELOCITY: (hit(Fault.VELOCITY), qd, L.velocity, "qd [rad/s]"),
        Fault.ROM_NEAR: (hit(Fault.ROM_NEAR), q, np.where(hit(BAND_LOW), L.q_min, L.q_max), "q [rad]"),
        Fault.TORQUE_LIMIT: (hit(Fault.TORQUE_LIMIT), tau_cmd, L.tau, "tau_cmd [N·m]"),
        Fault.RATE_LIMIT: (
            hit(Fault.RATE_LIMIT),
            (target - last_tau) / period,
            L.rate,
            "requested dtau/dt [N·m/s]",
        ),
    }
    per_leg = {
        Fault.WATCHDOG: (age, lost, "t - last_valid_state_t [s]"),
        Fault.STALE: (age, timeout, "t - last_valid_state_t [s]"),
        Fault.STOP: (1.0, None, "stop_requested"),
        Fault.DEVICE_STOP: (1.0, None, "device_stop"),
        Fault.DEVICE_FAULT: (1.0, None, "device_fault"),
    }
    return _events(new, t, per_joint, per_leg)


def leg_verdict(q: np.ndarray, qd: np.ndarray, tau_cmd: tuple[float, float], t: float, state: SupervisorState,
                limits: SafetyLimits, period: float, core: tuple, joint: np.ndarray,
                target: np.ndarray, tau_measured: np.ndarray | None = None,
                lost_after: float | None = None) -> Verdict:  # fmt: skip
    """``supervise``'s verdict for one leg from what its compiled core (``supervise_kernel.supervise_leg``)
    returned (``core``) and wrote (``joint``, ``target``), for a caller that ran the core itself (``lost_after``:
    the latching age it was given)."""
    tau0, tau1, faults, latched, saturated, adapt, ramp, armed, age = core
    tau = np.array((tau0, tau1))
    tau.setflags(write=False)
    new = int(faults) & ~(int(state.last_faults) | int(state.latched))
    events: tuple[FaultEvent, ...] = ()
    if new:
        events = fault_events(np.asarray(new, dtype=np.int64), np.asarray(t, dtype=float), np.asarray(q, dtype=float),
                              np.asarray(qd, dtype=float), np.asarray(tau_cmd, dtype=float), limits, period,
                              state.last_tau, joint, target, np.asarray(age, dtype=float),
                              tau_measured=tau_measured, lost_after=lost_after)  # fmt: skip
    return _one_leg(tau, faults, latched, saturated, adapt, ramp, armed, state, events)


def _one_leg(tau: np.ndarray, faults: Any, latched: Any, saturated: Any, adapt: Any, ramp: Any, armed: Any,
             state: SupervisorState, events: tuple[FaultEvent, ...]) -> Verdict:  # fmt: skip
    # One leg's verdict: Python scalars, the Fault values, the next state.
    return Verdict(tau, _fault(faults), _fault(latched), bool(saturated), bool(adapt), float(ramp),
                   _new_state(armed, state.arm_time, latched, tau, faults), events)  # fmt: skip


def _events(new: np.ndarray, t: np.ndarray, per_joint: dict, per_leg: dict) -> tuple[FaultEvent, ...]:
    # Runs only on a tick where a fault rises: loops over the events, not over the legs.
    out = []
    batch = new.shape
    for fault in Fault:
        rising = (new & int(fault)) != 0
        if fault == Fault.NONE or not np.any(rising):
            continue
        if fault in per_joint:
            mask, value, limit, quantity = per_joint[fault]
            hits = np.broadcast_to(mask & rising[..., None], (*batch, 2))
            value = np.broadcast_to(value, hits.shape)
            limit = None if limit is None else np.broadcast_to(limit, hits.shape)
            for idx in zip(*np.nonzero(hits)):
                lim = None if limit is None else float(limit[idx])
                out.append(FaultEvent(float(np.broadcast_to(t, batch)[idx[:-1]]), fault, int(idx[-1]),
                                      float(value[idx]), lim, quantity, tuple(int(i) for i in idx[:-1])))  # fmt: skip
        else:
            value, limit, quantity = per_leg[fault]
            value = np.broadcast_to(value, batch)
            for idx in zip(*np.nonzero(rising)) if batch else [()]:
                out.append(FaultEvent(float(np.broadcast_to(t, batch)[idx]), fault, None, float(value[idx]), limit,
                                      quantity, tuple(int(i) for i in idx)))  # fmt: skip
    return tuple(out)


def arm(state: SupervisorState, t: float) -> Transition:
    """Arm at time ``t`` [s]: torque ramps in over ARM_RAMP_S. Refused while any fault is latched (all legs or none).

    Legs already armed keep their ramp (arming again must not drop the torque to zero).
    """
    latched = np.asarray(state.latched)
    if np.any(latched != 0):
        names = sorted({fault_names(v) for v in np.ravel(latched) if v})
        return Transition(state, False, f"cannot arm while a fault holds ({', '.join(names)}): reset it first")
    if not math.isfinite(t):
        return Transition(state, False, f"cannot arm at a non-finite time t = {t!r} s")
    armed = np.asarray(state.armed)
    arm_time = np.where(armed, state.arm_time, t)
    return Transition(dataclasses.replace(state, armed=np.ones_like(armed), arm_time=arm_time), True)


def disarm(state: SupervisorState) -> SupervisorState:
    """Disarm: zero torque from the next tick (no fault; ``arm`` brings it back with the ramp)."""
    return dataclasses.replace(state, armed=np.zeros_like(np.asarray(state.armed)))


def reset(state: SupervisorState) -> SupervisorState:
    """Clear every latched fault (an operator's act). Stays disarmed: torque comes back only with ``arm``."""
    none = np.zeros_like(np.asarray(state.latched))
    return dataclasses.replace(state, armed=np.zeros_like(np.asarray(state.armed)), latched=none, last_faults=none)


def set_limits(state: SupervisorState, old: SafetyLimits, new: SafetyLimits) -> LimitsChange:
    """Change the limits: a change that raises any of them needs every leg disarmed; lowering applies at once."""
    raised = old.raised_fields(new)
    if raised and np.any(state.armed):
        return LimitsChange(old, False, f"raising {', '.join(raised)} needs the system disarmed: disarm, change, arm")
    return LimitsChange(new, True)
