"""Gain sets: the force field's gains (Eq. 10–17) and the adaptation law's (Eq. 33), and where they may run.

A gain set records the study it was made for. The paper's sets are very stiff
(K_n = 1.56e10 N/m³) and run only in the continuous-time study; the sampled loop refuses any set
that fails the discrete-time check ``check_sampled`` at its rate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from exoffc_core.errors import GainSetNotAllowed

if TYPE_CHECKING:
    from exoffc_core.model.gait_path import GaitPath

NOMINAL_SCALE = (1.0, 0.3, 0.2, 2.0, 10.0, 3.0, 5.0, 45.0)
"""a_nom: the order of magnitude of each entry of a for an adult leg (units of Eq. 27)."""

Study = Literal["sampled", "continuous"]
STEPS_PER_CYCLE = 2
"""A gait cycle (a stride) is two steps: cadence [steps/min] = 120 × [gait cycles/s]."""
DEFAULT_CADENCE_STEPS_PER_MIN = 42.0
"""The ``natural`` set's cadence: a 2.86 s cycle, about the default set's (L / c = 2.85 s on the default path)."""
NATURAL_CURVATURE_CAP = 200.0
"""[1/m]: the ``natural`` set's cap on the κ of Ω, above the whole-step reference's turn (docs/path.md)."""
NATURAL_GRAVITY_GAIN = 2.5
"""The ``natural`` set's P on the gravity estimates a5–a8 [a_nom²] (the default's is 10): slow enough that the
compensation yields to a patient who walks (robot work at full effort 24 % of its 0 % value, against 42 %), fast
enough that a passive leg from â = 0 tracks within 1.5 mm by its fifth cycle (docs/gains.md §Adaptation that
yields)."""
NATURAL_NORMAL_SCALE = 0.0001
"""D_n [m] of the ``natural`` set: a normal pull of 1 N at 0.1 mm (K_n = 10⁴ N/m; the default's 0.25 mm), which
holds the leg on the whole step while the slower gravity estimate is still learning."""
NATURAL_NORMAL_DAMPING = 300.0
"""K_dn [N·s/m] of the ``natural`` set (the default's 200): damps the stiffer pull's knee ripple; at 400 and above
a 0.5 mrad encoder noise trips the knee's velocity limit (docs/gains.md)."""
CADENCE_RANGE_STEPS_PER_MIN = (12.0, 180.0)
"""The cadences natural timing accepts [steps/min] (``FieldGains.cadence``: 0.1–1.5 gait cycles/s)."""


MAX_FORGETTING_RATE = 1.0
"""[1/s]: the largest forgetting rate accepted (a time constant of 1 s: faster would forget within a gait cycle)."""


def cycles_per_second(steps_per_min: float) -> float:
    """A cadence given in steps/min, as clinicians give it, in gait cycles per second (``FieldGains.cadence``)."""
    return steps_per_min / STEPS_PER_CYCLE / 60.0


def steps_per_minute(cadence: float) -> float:
    """A cadence in gait cycles per second in steps/min, as clinicians give it (``cycles_per_second``'s inverse)."""
    return cadence * STEPS_PER_CYCLE * 60.0


class AdaptationGains(BaseModel):
    """Adaptation law â̇ = −P Yᵀ p (Eq. 33) with its practical guards."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    gain: tuple[tuple[float, ...], ...] = Field(description="P: adaptation gain, symmetric positive definite, 8×8")
    lower_bound: tuple[float, ...] | None = Field(None, description="box on â: lower bounds (None: no box)")
    upper_bound: tuple[float, ...] | None = Field(None, description="box on â: upper bounds (None: no box)")
    dead_zone: float = Field(0.0, ge=0.0, le=1.0, description="no adaptation while |p| ≤ this [m/s]")
    error_gate: float | None = Field(
        None, gt=0.0, le=10.0, description="adaptation holds while |p| exceeds this [m/s] (None: never)"
    )
    freeze_below_assistance: float = Field(
        0.2, ge=0.0, le=1.0, description="adaptation freezes while the field's assistance level is below this fraction"
    )
    forgetting_rate: tuple[float, ...] | None = Field(
        None,
        description="forgetting (formulation §Extension 2): ρ_i [1/s] per parameter, the rate at which â_i decays to "
        "â_0,i while p = 0 (Σ = diag(ρ_i / P_ii)). None: no forgetting (Eq. 33, the paper)",
    )  # fmt: skip
    forgetting_target: tuple[float, ...] | None = Field(
        None, description="â_0: the model forgetting decays toward (None: zeros, no compensation)"
    )
    forgetting_on_hardware: bool = Field(
        False, description="forgetting runs against real hardware too (False: in simulation only)"
    )

    @field_validator("gain", mode="before")
    @classmethod
    def _diagonal_shorthand(cls, v: object) -> object:
        arr = np.asarray(v, dtype=float)
        if arr.ndim == 1:
            arr = np.diag(arr)
        return tuple(tuple(float(x) for x in row) for row in arr)

    @model_validator(mode="after")
    def _check(self) -> AdaptationGains:
        P = np.asarray(self.gain)
        if P.shape != (8, 8):
            raise ValueError(f"gain: P must be 8×8 (or a diagonal of 8), got shape {P.shape}")
        if not np.allclose(P, P.T, rtol=1e-12, atol=0.0):
            raise ValueError("gain: P must be symmetric")
        if np.min(np.linalg.eigvalsh(P)) <= 0.0:
            raise ValueError("gain: P must be positive definite")
        if (self.lower_bound is None) != (self.upper_bound is None):
            raise ValueError("lower_bound and upper_bound: give both or neither")
        if self.lower_bound is not None and self.upper_bound is not None:
            if len(self.lower_bound) != 8 or len(self.upper_bound) != 8:
                raise ValueError("lower_bound, upper_bound: need 8 entries each")
            if any(lo >= hi for lo, hi in zip(self.lower_bound, self.upper_bound)):
                raise ValueError("lower_bound must be < upper_bound for every parameter")
            if not np.all(P == np.diag(np.diag(P))):
                # Clipping â to the box (and zeroing the rate's outward components) is the projection onto the box in
                # the metric P⁻¹ only when P is diagonal: with a full P the box would break the Lyapunov argument.
                raise ValueError("a box on â (lower_bound, upper_bound) needs a diagonal gain P: give a diagonal P, "
                                 "or no bounds with a full one")  # fmt: skip
        for name in ("forgetting_rate", "forgetting_target"):
            v = getattr(self, name)
            if v is not None and len(v) != 8:
                raise ValueError(f"{name}: needs 8 entries, got {len(v)}")
        if self.forgetting_rate is not None and not all(0.0 <= r <= MAX_FORGETTING_RATE for r in self.forgetting_rate):
            raise ValueError(f"forgetting_rate: every rate must be in [0, {MAX_FORGETTING_RATE}] 1/s")
        if self.forgetting_target is not None and self.lower_bound is not None and self.upper_bound is not None:
            bounds = zip(self.forgetting_target, self.lower_bound, self.upper_bound)
            outside = [i + 1 for i, (a0, lo, hi) in enumerate(bounds) if not lo <= a0 <= hi]
            if outside:
                raise ValueError(f"forgetting_target: a{outside[0]} lies outside the box on â (forgetting would push "
                                 "â against a bound)")  # fmt: skip
        return self

    def with_gravity_forgetting(self, rate: float) -> AdaptationGains:
        """This law with forgetting rate ``rate`` [1/s] on the gravity estimates a5–a8, the inertial ones' kept: the
        one knob the dashboard and the sweep grid give (validated like any set)."""
        inertial = (0.0,) * 4 if self.forgetting_rate is None else self.forgetting_rate[:4]
        return AdaptationGains.model_validate({**self.model_dump(), "forgetting_rate": (*inertial, *(rate,) * 4)})

    @property
    def gravity_forgetting(self) -> float:
        """ρ of a8 [1/s] (``with_gravity_forgetting``'s knob; 0 without forgetting)."""
        return 0.0 if self.forgetting_rate is None else self.forgetting_rate[7]

    @property
    def forgets(self) -> bool:
        """Whether the law has a forgetting term (some ρ_i > 0)."""
        return self.forgetting_rate is not None and any(r > 0.0 for r in self.forgetting_rate)

    @property
    def forgetting_weights(self) -> np.ndarray:
        """Σ (8,), the diagonal of formulation §Extension 2's weight: Σ_i = ρ_i / P_ii (zeros: no forgetting)."""
        if self.forgetting_rate is None:
            return np.zeros(8)
        return np.asarray(self.forgetting_rate, dtype=float) / np.diag(self.P)

    @property
    def forgetting_model(self) -> np.ndarray:
        """â_0 (8,): what forgetting decays â toward."""
        return np.zeros(8) if self.forgetting_target is None else np.asarray(self.forgetting_target, dtype=float)

    @property
    def P(self) -> np.ndarray:
        """P as an array, shape (8, 8)."""
        return np.asarray(self.gain)

    @property
    def is_diagonal(self) -> bool:
        P = self.P
        return bool(np.all(P == np.diag(np.diag(P))))

    @classmethod
    def scaled(cls, inertial: float, gravity: float, box: float | None = None, **kw: Any) -> AdaptationGains:
        """P = diag(inertial·a_nom² for a1–a4, gravity·a_nom² for a5–a8); optional box |â_i| ≤ box·a_nom,i."""
        nom = np.asarray(NOMINAL_SCALE)
        diag = np.concatenate([inertial * nom[:4] ** 2, gravity * nom[4:] ** 2])
        bounds = {} if box is None else {"lower_bound": tuple(-box * nom), "upper_bound": tuple(box * nom)}
        return cls(gain=tuple(diag), **bounds, **kw)


DEFAULT_FORGETTING_RATE = (0.0, 0.0, 0.0, 0.0, 0.1, 0.1, 0.1, 0.1)
"""The default set's ρ [1/s]: the gravity estimates a5–a8 decay with a 10 s time constant (3.5 cycles) where the
gradient does not hold them; the inertial ones not at all, since forgetting them costs tracking and buys no yield
(docs/gains.md §Forgetting)."""


def _default_adaptation() -> AdaptationGains:
    return AdaptationGains.scaled(0.03, 10.0, box=3.0, dead_zone=0.005, forgetting_rate=DEFAULT_FORGETTING_RATE)


def _natural_adaptation() -> AdaptationGains:
    return AdaptationGains.scaled(
        0.03, NATURAL_GRAVITY_GAIN, box=3.0, dead_zone=0.005, forgetting_rate=DEFAULT_FORGETTING_RATE
    )


def _paper_adaptation() -> AdaptationGains:
    # The paper gives no P: 5·diag(a_nom²), held while |p| > 0.02 m/s (docs/gains.md).
    return AdaptationGains.scaled(5.0, 5.0, error_gate=0.02, freeze_below_assistance=0.0)


class FieldGains(BaseModel):
    """A gain set: the tunnel force field (Eq. 10–17) and the adaptation law. ``FieldGains()`` is the default set.

    The default is the practical set for a 1 kHz sampled loop (docs/gains.md); the paper's
    stiff sets are ``FieldGains.paper()`` (Fig. 6–11) and ``FieldGains.paper_fig5()``.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    name: str = Field("default", max_length=64, description="label of the set")
    tunnel_half_width: float = Field(0.05, gt=0.0, le=0.5, description="D_t [m]: tangential push acts while |d| ≤ D_t")
    tangential_push: float = Field(50.0, ge=0.0, le=1e4, description="K_ft [N]")
    tangential_damping: float = Field(100.0, gt=0.0, le=1e5, description="K_dt [N·s/m]")
    normal_damping: float = Field(200.0, ge=0.0, le=1e5, description="K_dn [N·s/m]")
    normal_scale: float = Field(0.00025, gt=0.0, le=0.5, description="D_n [m]: |d| where the normal pull is 1 N")
    normal_exponent: int = Field(1, ge=1, le=9, description="n (odd): normal pull −K_n dⁿ, K_n = 1/D_nⁿ")
    curvature_cap: float = Field(
        50.0, gt=0.0, le=1e6, description="|κ| used in the frame rotation Ω is capped here [1/m]"
    )
    cadence: float | None = Field(
        None,
        ge=cycles_per_second(CADENCE_RANGE_STEPS_PER_MIN[0]),
        le=cycles_per_second(CADENCE_RANGE_STEPS_PER_MIN[1]),
        description="natural timing: gait cycles per second f [1/s] (steps/min = 120 f); the field pushes toward the "
        "speed profile c(σ) = f g(σ) and K_ft is not used. None: constant speed c = K_ft / K_dt (the paper's form)",
    )  # fmt: skip
    adaptation: AdaptationGains = Field(default_factory=_default_adaptation)
    study: Study = Field("sampled", description="where the set may run: 'sampled' loop or 'continuous' study only")

    @field_validator("normal_exponent")
    @classmethod
    def _odd(cls, n: int) -> int:
        if n % 2 != 1:
            raise ValueError(f"normal_exponent n must be odd, got {n}")
        return n

    @property
    def free_speed(self) -> float:
        """c = K_ft / K_dt [m/s]: the tangential speed the field settles to (Eq. 18)."""
        return self.tangential_push / self.tangential_damping

    @property
    def steps_per_min(self) -> float | None:
        """The cadence in steps/min, as clinicians give it (None: constant speed)."""
        return None if self.cadence is None else steps_per_minute(self.cadence)

    @property
    def natural_timing(self) -> bool:
        """The field pushes toward the natural speed profile c(σ) = cadence · g(σ) (else toward c = K_ft / K_dt)."""
        return self.cadence is not None

    def cycle_time(self, path_length: float) -> float:
        """The gait cycle [s] the field sets: 1 / cadence with natural timing, L / c at constant speed."""
        return 1.0 / self.cadence if self.cadence is not None else path_length / self.free_speed

    @property
    def normal_stiffness(self) -> float:
        """K_n = 1 / D_nⁿ [N/mⁿ]."""
        return 1.0 / self.normal_scale**self.normal_exponent

    def replace(self, **change: object) -> FieldGains:
        """A validated copy with some fields changed."""
        return FieldGains.model_validate({**self.model_dump(), **change})

    @classmethod
    def paper(cls) -> FieldGains:
        """The paper's gains for Fig. 6–11 (continuous study only).

        The paper gives no adaptation gain: P = 5·diag(a_nom²), with adaptation held while
        |p| > 0.02 m/s (the initial snap onto the path, which otherwise throws â far off).
        """
        return cls(
            name="paper",
            tunnel_half_width=0.01,
            tangential_push=90.0,
            tangential_damping=2000.0,
            normal_damping=17000.0,
            normal_scale=0.0004,
            normal_exponent=3,
            adaptation=_paper_adaptation(),
            study="continuous",
        )

    @classmethod
    def paper_fig5(cls) -> FieldGains:
        """The paper's gains for Fig. 5 (continuous study only)."""
        return cls(
            name="paper-fig5",
            tunnel_half_width=0.005,
            tangential_push=100.0,
            tangential_damping=25.0,
            normal_damping=50.0,
            normal_scale=0.0025,
            normal_exponent=3,
            adaptation=_paper_adaptation(),
            study="continuous",
        )

    @classmethod
    def natural(cls, steps_per_min: float = DEFAULT_CADENCE_STEPS_PER_MIN) -> FieldGains:
        """The set for natural gait on the whole-step reference: natural timing (formulation §Extension 1) at a
        cadence [steps/min], the field pushing toward c(σ) = f g(σ), f = steps_per_min / 120 gait cycles per second,
        and an adaptation that yields (§Extension 2). The default cadence gives about the default set's cycle on the
        default path (2.86 s against 2.85 s), so the two compare. Against the default set: a slower gravity gradient
        (``NATURAL_GRAVITY_GAIN``), a stiffer and better damped normal pull (``NATURAL_NORMAL_SCALE``,
        ``NATURAL_NORMAL_DAMPING``), and a cap on the κ of Ω,
        200 1/m, above the whole-step reference's heel-strike turn (150 1/m), so Ω is exact on both references (the
        rounded one's |κ| ≤ 50 1/m never reaches a cap)."""
        return cls(
            name="natural",
            cadence=cycles_per_second(steps_per_min),
            curvature_cap=NATURAL_CURVATURE_CAP,
            normal_scale=NATURAL_NORMAL_SCALE,
            normal_damping=NATURAL_NORMAL_DAMPING,
            adaptation=_natural_adaptation(),
        )

    @classmethod
    def named(cls, name: str) -> FieldGains:
        """A named set: ``default``, ``natural``, ``paper`` (= ``paper-fig6``) or ``paper-fig5``."""
        sets: dict[str, Callable[[], FieldGains]] = {
            "default": cls,
            "natural": cls.natural,
            "paper": cls.paper,
            "paper-fig6": cls.paper,
            "paper-fig5": cls.paper_fig5,
        }
        if name not in sets:
            raise KeyError(f"unknown gain set {name!r}; known: {sorted(sets)}")
        return sets[name]()


def check_timing(gains: FieldGains, path: GaitPath) -> None:
    """Refuse (``GainSetNotAllowed``) a timing ``path`` was not made for (docs/path.md): a constant speed on a reference
    made for natural timing (at 0.5 m/s the whole step's heel-strike turn of |κ| ≤ 150 1/m asks c² κ ≈ 37 m/s², three
    times what the rounded one was made for), or a cadence above the highest it was made for
    (``GaitPath.highest_cadence``: where c² κ reaches the bound it was shaped for, ``model.whole_step``)."""
    if path.natural_timing_only and gains.cadence is None:
        raise GainSetNotAllowed(
            f"gain set {gains.name!r} pushes at a constant speed, and this path is the whole-step reference, made for "
            "natural timing (its heel-strike turn would ask about 37 m/s² at 0.5 m/s): give a cadence, or use the "
            "rounded reference"
        )
    highest = path.highest_cadence
    if gains.cadence is not None and highest is not None and gains.cadence > highest:
        raise GainSetNotAllowed(
            f"cadence {steps_per_minute(gains.cadence):.1f} steps/min is above the {steps_per_minute(highest):.1f} "
            "steps/min this reference was made for (the foot's acceleration normal to the path would pass what it "
            "was shaped for): choose a slower cadence, or the rounded reference"
        )


def check_sampled(gains: FieldGains, rate_hz: float, m_min: float = 1.0, d_max: float | None = None) -> None:
    """Refuse a gain set that is not safe in a sampled loop at ``rate_hz`` (raises ``GainSetNotAllowed``).

    With T = 1/rate and the smallest effective task-space mass m_min [kg] (≈ 1 kg for an
    adult leg), an explicit sampled loop needs K_dt·T/m_min ≤ 1 and K_dn·T/m_min ≤ 1 (damping
    that does not overshoot within one sample) and n·K_n·d_max^(n−1)·T²/m_min ≤ 0.1 (the normal
    stiffness well below the sampling limit), checked out to d_max = 2·D_t unless given.
    """
    if gains.study != "sampled":
        raise GainSetNotAllowed(
            f"gain set {gains.name!r} is for the {gains.study} study only; the sampled loop needs a set made for it"
        )
    T = 1.0 / rate_hz
    d_max = 2.0 * gains.tunnel_half_width if d_max is None else d_max
    n = gains.normal_exponent
    checks = {
        "K_dt·T/m_min ≤ 1": gains.tangential_damping * T / m_min,
        "K_dn·T/m_min ≤ 1": gains.normal_damping * T / m_min,
        "n·K_n·d_max^(n−1)·T²/m_min ≤ 0.1": n * gains.normal_stiffness * d_max ** (n - 1) * T**2 / m_min / 0.1,
    }
    for bound, ratio in checks.items():
        if not math.isfinite(ratio) or ratio > 1.0:
            raise GainSetNotAllowed(
                f"gain set {gains.name!r} fails the discrete-time check {bound} at {rate_hz:g} Hz "
                f"(ratio to the bound {ratio:.3g}); lower the gain or raise the rate"
            )
