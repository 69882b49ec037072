"""The adaptive assist-as-needed force-field controller (paper Eq. 19–36; docs/formulation.md §Control and adaptation).

One pure control law, ``control_law``: (state, phase guess, â, settings) → output. The
sampled loop (``AdaptiveFFC.step``) and the continuous-time ODE both call it; in the ODE the
phase σ and â are states, so nothing here depends on a previous call. Its arithmetic is
``law_kernel.leg_law`` (compiled), which the batched loop runs for each leg too; this module
turns the settings into the kernel's records and its result into a ``ControlOutput``.

In joint space the regressor of Eq. 27 is Y = Rᵀ J⁻ᵀ W(q, q̇, q̇_r, q̈_r), where W is the
Slotine–Li regressor of the leg (``leg_model.regressor``) at the reference rates

    q̇_r = J⁻¹ c t̂,    q̈_r = J⁻¹ (ω c n̂ − J̇ q̇_r),    ω = κ v_t / (1 − κ d),

because H_p [c, 0] = Rᵀ H_x R [c, 0] + A Ω [c, 0] = Rᵀ J⁻ᵀ (M q̈_r + C q̇_r) and G_p = Rᵀ J⁻ᵀ G.
The term ω c n̂ is the exact rotating-frame term A Ω; ``exact_frame=False`` drops it (the paper's
Ω = 0). The torque τ = Jᵀ R (Y â + F_total) = W â + Jᵀ R F_total needs no J⁻ᵀ.

**Near the knee singularity** (q2 → 0, det J = −l1 l2 sin q2 → 0), J⁻¹ grows without bound.
Below |sin q2| = sin(SINGULAR_FULL) the reference rates fade smoothly (factor β), reaching zero
at sin(SINGULAR_ZERO); adaptation is scaled by the same β, so it freezes there. The field
Jᵀ R F_total and the gravity compensation W_G â stay on: they need no inverse.

**The knee guard.** A task-space law is blind to the elbow posture: where the path passes
within millimetres of full reach (mid-stance: 3.7 mm on the default reference), an outward
error straightens the leg and momentum carries the knee through q2 = 0 into the mirrored,
hyperextended posture, which reaches the same foot points. Below SINGULAR_FULL the law adds a
joint-space knee torque that flexes the knee back, K (q2_g − q2) − D q̇2 (``knee_guard``).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from exoffc_core.control import law_kernel as K
from exoffc_core.control.gains import FieldGains
from exoffc_core.errors import InvalidParameter
from exoffc_core.model import kinematics
from exoffc_core.model.gait_path import GaitPath, PathProjection

Mode = Literal["adaptive", "known", "field_only", "none"]
CONTROL_MODES: tuple[str, ...] = ("adaptive", "known", "field_only", "none")

SINGULAR_FULL = K.SINGULAR_FULL
SINGULAR_ZERO = K.SINGULAR_ZERO
KNEE_GUARD_STIFFNESS = K.KNEE_GUARD_STIFFNESS
KNEE_GUARD_DAMPING = K.KNEE_GUARD_DAMPING
singularity_fade = K.singularity_fade
knee_guard = K.knee_guard


_SWITCHES: dict[int, tuple] = {}
"""``ControlSettings.switches`` of the settings last asked (a loop asks the same settings every tick)."""


@dataclasses.dataclass(frozen=True, slots=True)
class ControlSettings:
    """Everything the control law needs besides the state: the path, the gains and the mode."""

    path: GaitPath
    gains: FieldGains
    mode: Mode = "adaptive"
    exact_frame: bool = True
    """Use the exact rotating-frame H_p (True) or the paper's Ω = 0 form (False)."""
    field_scale: float = 1.0
    """Assistance level applied to F_total, in [0, 1]."""
    compensation_scale: float = 1.0
    """Level applied to the model compensation Y â, in [0, 1]."""
    adapt: bool = True
    """False freezes adaptation (paused, frozen by the user, torque limited)."""
    max_phase_step: float = 0.01
    """Bound on |Δσ| [m] between the phase guess and the projection."""
    blend_from: FieldGains | None = None
    """During a ramp that changes n (``ramp.GainRamp``): the old set, whose field force is blended in."""
    blend: float = 1.0
    """Weight of ``gains``' field force in that blend, in [0, 1] (the old set gets 1 − blend)."""
    on_hardware: bool = False
    """The law drives real hardware: forgetting runs only where the gain set allows it there."""

    def __post_init__(self) -> None:
        for name in ("field_scale", "compensation_scale"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise InvalidParameter(f"{name} must be in [0, 1], got {v!r}")

    def switches(self) -> tuple[K.LawSwitches, K.FieldRecord]:
        """What the compiled law reads of these settings besides the gains: the switches, and the field
        a ramp blends from (the gains' own when none)."""
        hit = _SWITCHES.get(id(self))
        if hit is not None and hit[0] is self:
            return hit[1]
        compensate = self.mode in ("adaptive", "known") and self.compensation_scale > 0.0
        ad = self.gains.adaptation
        learning = (
            self.mode == "adaptive"
            and self.adapt
            and adaptation_held(self.gains, self.field_scale, self.compensation_scale) is None
        )
        forgetting = learning and ad.forgets and (ad.forgetting_on_hardware or not self.on_hardware)
        blending = self.blend_from is not None and self.blend < 1.0
        old = K.law_gains(self.blend_from if blending else self.gains).field  # type: ignore[arg-type]
        switches = K.LawSwitches(self.mode != "none", compensate, learning, forgetting, self.exact_frame,
                                 float(self.field_scale), float(self.compensation_scale),
                                 float(self.blend) if blending else 1.0, float(self.max_phase_step))  # fmt: skip
        if len(_SWITCHES) > 32:
            _SWITCHES.clear()
        _SWITCHES[id(self)] = (self, (switches, old))
        return switches, old


def adaptation_held(gains: FieldGains, field_scale: float, compensation_scale: float) -> str | None:
    """Why adaptation holds at these levels (None: it runs, in mode "adaptive" unless frozen), in words for the GUI.

    Adaptation runs only at the full compensation level: with F = λ Y â + F_total, Eq. 33 would drive λ â → a,
    undoing the level and over-compensating by 1/λ when it is restored (formulation §Extension 2); the compensation
    yields through forgetting instead. Below the field's floor (``freeze_below_assistance``) the field barely guides
    the leg, and p measures the patient's own gait rather than a model error.
    """
    if compensation_scale < 1.0:
        return "adaptation holds: the compensation level is below 100 %"
    floor = gains.adaptation.freeze_below_assistance
    if field_scale < floor:
        return f"adaptation holds: the field's level is below {100.0 * floor:.0f} %"
    return None


@dataclasses.dataclass(frozen=True, slots=True)
class ControlOutput:
    """One evaluation of the control law."""

    tau: np.ndarray
    """Joint torque command τ = Jᵀ R F [N·m], shape (2,)."""
    a_hat_dot: np.ndarray
    """â̇ = −P Yᵀ p (Eq. 33), zero when adaptation is off, shape (8,)."""
    projection: PathProjection
    """P_d, σ, t̂, n̂, d, κ."""
    s_dot: float
    """Phase rate σ̇ = v_t / (|C'| (1 − κ d)) [m/s]."""
    foot: np.ndarray
    """Foot P in frame 0 [m], shape (2,)."""
    v_m: np.ndarray
    """Foot velocity in O_p, (v_t, v_n) [m/s], shape (2,)."""
    F_total: np.ndarray
    """Field force in O_p (after the assistance level) [N], shape (2,)."""
    F: np.ndarray
    """Total task force in O_p, Y â + F_total [N], shape (2,): τ = Jᵀ R F + ``tau_joint``."""
    Y: np.ndarray
    """Regressor Y (Eq. 26) at this state, shape (2, 8) (zero rows where faded out)."""
    beta: float
    """Singularity fade factor in [0, 1]."""
    tau_knee_guard: float
    """Knee-guard torque included in τ[1] [N·m] (0 unless q2 < 6°)."""
    tau_joint: np.ndarray
    """The part of τ applied in joint space, not through F [N·m], shape (2,): the knee guard and, where the
    singularity fade is 0 (q2 below 3°, Y zero), the gravity compensation W_G â."""


def path_regressor(
    l1: float, l2: float, q: np.ndarray, qd: np.ndarray, pr: PathProjection, c: float, omega: float,
    c_rate: float = 0.0,
) -> np.ndarray:  # fmt: skip
    """Y with Y a = H_p [c, 0] + A [ċ, 0] + G_p (Eq. 26–27, exact H_p when ω ≠ 0; ċ = ``c_rate`` = c'(σ) σ̇, 0 at
    constant speed), shape (2, 8) (requires sin q2 ≠ 0)."""
    W, Y = np.empty((2, 8)), np.empty((2, 8))
    K.path_regressors(l1, l2, float(q[0]), float(q[1]), float(qd[0]), float(qd[1]), float(pr.t[0]), float(pr.t[1]),
                      float(c), float(omega), float(c_rate), 1.0, W, Y)  # fmt: skip
    return Y


def adaptation_rate(Y: np.ndarray, p: np.ndarray, gains: FieldGains, a_hat: np.ndarray | None = None) -> np.ndarray:
    """â̇ = −P (Yᵀ p + Σ (â − â_0)) (Eq. 33 with formulation §Extension 2's forgetting, at ``a_hat``: zeros when not
    given), with the dead zone and the error gate on |p| of the gain set (no box).

    Dead zone: no gradient term while |p| ≤ dz, and p scaled by (1 − dz/|p|) above it (continuous
    in p); forgetting runs in the zone too. Error gate: no adaptation at all while |p| > gate (large
    transients such as the initial approach to the path, where p reflects the field's pull rather
    than model error).
    """
    out = np.empty(8)
    ad = K.law_gains(gains).adaptation._replace(box=False)
    a = np.zeros(8) if a_hat is None else np.ascontiguousarray(a_hat, dtype=float)
    K.adaptation_rate(np.ascontiguousarray(Y, dtype=float), float(p[0]), float(p[1]), a, ad, 1.0, True, out)
    return out


def project_rate_to_bounds(a_hat: np.ndarray, a_hat_dot: np.ndarray, gains: FieldGains) -> np.ndarray:
    """Projection of â̇ onto the box of the gain set: components pushing out at a bound are zeroed."""
    out = np.empty(8)
    K.project_to_box(np.asarray(a_hat, dtype=float), np.asarray(a_hat_dot, dtype=float), K.law_gains(gains).adaptation,
                     out)  # fmt: skip
    return out


def control_law(
    q: np.ndarray, qd: np.ndarray, s_guess: float | None, a_hat: np.ndarray, settings: ControlSettings
) -> ControlOutput:
    """The controller, Eq. 19–36 (docs/formulation.md): F = Y â + F_total, τ = Jᵀ R F, â̇ = −P Yᵀ p.

    Args:
        q: Joint angles [rad], shape (2,).
        qd: Joint rates [rad/s], shape (2,).
        s_guess: Phase σ [m] to continue from (None: global projection, e.g. at start).
        a_hat: Parameter estimate â (Eq. 27 units), shape (8,). For mode "known", pass a.
        settings: Path, gains, mode and levels.

    Returns:
        The torque, â̇, projection and the intermediate task-space quantities.
    """
    path = settings.path
    s0, track = start_phase(path, q, s_guess)
    a = np.asarray(a_hat, dtype=float)
    if not (a.flags.c_contiguous and a.flags.writeable):  # one compiled signature: writable, contiguous
        a = a.copy()
    W, Y, a_dot = np.empty((2, 8)), np.empty((2, 8)), np.empty(8)
    gains = K.law_gains(settings.gains)
    switches, blend_from = settings.switches()
    r = K.leg_law(float(q[0]), float(q[1]), float(qd[0]), float(qd[1]), path.l1, path.l2, a, s0, track,
                  path.spline_table, gains.field, gains.adaptation, switches, blend_from, W, Y, a_dot)  # fmt: skip
    return law_output(r, path, Y, a_dot)


def start_phase(
    path: GaitPath, q: np.ndarray, s_guess: float | None, qd: np.ndarray | None = None
) -> tuple[float, bool]:
    """The phase the law continues from and whether it tracks from it (a Newton step), for a guess or none
    (None: where tracking starts, a run, an Arm, a pose reset: ``GaitPath.seed`` of the foot, the global projection
    except in the path's ambiguity zones, where the joint rates ``qd`` pick the stretch the foot moves forward on)."""
    if s_guess is None:
        foot = kinematics.foot_position(path.l1, path.l2, q)
        rates = None if qd is None else np.asarray(qd, dtype=float)
        moving = rates is not None and bool(np.all(np.isfinite(rates)))  # a NaN rate picks nothing: the projection
        velocity = kinematics.jacobian(path.l1, path.l2, q) @ rates if moving else None
        return path.seed(foot, velocity).s, False
    return float(s_guess), True


def law_output(r: K.LawResult, path: GaitPath, Y: np.ndarray, a_dot: np.ndarray) -> ControlOutput:
    """The ``ControlOutput`` of one evaluation of the compiled law (its result ``r``, its Y and â̇ arrays)."""
    projection = PathProjection(
        point=np.array([r.px, r.py]), s=r.s, phase=path.gait_phase(r.s), t=np.array([r.tx, r.ty]),
        n=np.array([r.ty, -r.tx]), d=r.d, kappa=r.kappa, speed=r.speed,
    )  # fmt: skip
    return ControlOutput(np.array([r.tau_hip, r.tau_knee]), a_dot, projection, r.s_dot, np.array([r.foot_x, r.foot_y]),
                         np.array([r.v_t, r.v_n]), np.array([r.field_t, r.field_n]), np.array([r.force_t, r.force_n]),
                         Y, r.beta, r.guard, np.array([r.joint_hip, r.joint_knee]))  # fmt: skip


def compile_law(path: GaitPath, gains: FieldGains) -> None:
    """Compile the law's kernels (or load them from numba's cache) for the argument types every tick passes,
    before any tick: a pose on the path, at rest, from a global projection; the output is discarded."""
    q = np.array([np.pi, 0.5])
    control_law(q, np.zeros(2), None, np.zeros(8), ControlSettings(path, gains))
