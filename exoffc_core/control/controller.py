"""``AdaptiveFFC``: the sampled-data controller, a thin stateful wrapper around ``adaptive.control_law``.

Each ``step(q, q̇, dt)`` evaluates the control law at the current phase and estimate, applies
the torque limit (reported, never silent: ``saturated``), then advances σ and â by one sample
(explicit Euler for â, box projection by clipping). Adaptation is held while the torque is
limited, while frozen, and in the non-adaptive modes.
"""

from __future__ import annotations

import math

import numpy as np

from exoffc_core.control.gains import FieldGains, check_sampled, check_timing
from exoffc_core.control.law import (
    CONTROL_MODES,
    ControlOutput,
    ControlSettings,
    Mode,
    compile_law,
    control_law,
    law_output,
)
from exoffc_core.control.law_kernel import LawResult, euler_step, law_gains
from exoffc_core.control.ramp import GainRamp, LevelRamp
from exoffc_core.errors import InvalidParameter
from exoffc_core.model.gait_path import GaitPath


class AdaptiveFFC:
    """Adaptive assist-as-needed force-field controller for the sampled loop.

    Args:
        path: Desired path (built for the patient's l1, l2).
        l1: Thigh length [m]; checked against the path (None: take the path's).
        l2: Shank length [m]; checked against the path (None: take the path's).
        gains: Gain set (``FieldGains()``: the practical default).
        mode: "adaptive" (the paper), "known" (â held at ``true_theta``: Banala et al.'s
            non-adaptive field), "field_only" (no compensation) or "none" (zero torque).
        a_hat0: Initial estimate â(0), shape (8,) (default zeros).
        true_theta: The true a, required for mode "known" (simulation only).
        exact_frame: Exact rotating-frame H_p (True) or the paper's Ω = 0 (False).
        torque_limit: Per-joint limit |τ| ≤ limit [N·m] (None: no limit).
        max_phase_step: Bound on the phase step per sample [m].
    """

    def __init__(
        self,
        path: GaitPath,
        l1: float | None = None,
        l2: float | None = None,
        gains: FieldGains | None = None,
        mode: Mode = "adaptive",
        a_hat0: np.ndarray | None = None,
        true_theta: np.ndarray | None = None,
        exact_frame: bool = True,
        torque_limit: float | None = None,
        max_phase_step: float = 0.01,
    ) -> None:
        for name, given, built in (("l1", l1, path.l1), ("l2", l2, path.l2)):
            if given is not None and abs(given - built) > 1e-9:
                raise InvalidParameter(f"{name} = {given} m does not match the path, built for {name} = {built} m")
        if mode not in CONTROL_MODES:
            raise InvalidParameter(f"mode must be one of {CONTROL_MODES}, got {mode!r}")
        if mode == "known" and true_theta is None:
            raise InvalidParameter("mode 'known' needs true_theta (the true parameter vector a)")
        if torque_limit is not None and not (math.isfinite(torque_limit) and torque_limit > 0):
            raise InvalidParameter(f"torque_limit must be a finite positive torque [N·m], got {torque_limit!r}")
        self.path = path
        self.gains = gains if gains is not None else FieldGains()
        check_timing(self.gains, path)
        self.mode: Mode = mode
        self.exact_frame = exact_frame
        self.torque_limit = torque_limit
        self.max_phase_step = max_phase_step
        self._true_theta = None if true_theta is None else np.array(true_theta, dtype=float)
        self._a_hat0 = np.zeros(8) if a_hat0 is None else _vector8(a_hat0, "a_hat0")
        self._a_hat = self._a_hat0.copy()
        self._s: float | None = None
        self._checked_rate: float | None = None
        self.frozen = False
        self.on_hardware = False
        """The controller drives real hardware: forgetting runs only where the gain set allows it there."""
        self._assistance = LevelRamp(1.0, 1.0)
        self._compensation = LevelRamp(1.0, 1.0)
        self._ramp: GainRamp | None = None
        self.saturated = False
        """True when the last torque was limited (adaptation held for that sample)."""
        self._last: ControlOutput | None = None
        self._settings: tuple[tuple, ControlSettings] | None = None
        self._last_parts: tuple | None = None
        self.rejected_samples = 0
        """Samples refused for a non-finite state (zero torque was returned for each)."""
        compile_law(path, self.gains)  # here, not in the first tick

    @property
    def a_hat(self) -> np.ndarray:
        """Current estimate â, shape (8,) (a copy)."""
        return self.law_parameters().copy()

    def law_parameters(self) -> np.ndarray:
        """The parameters the law applies (not a copy): the true a in "known" mode (``set_mode`` requires them),
        else â."""
        if self.mode == "known":
            assert self._true_theta is not None, "set_mode('known') requires the true parameters"
            return self._true_theta
        return self._a_hat

    @property
    def assistance(self) -> float:
        """Overall assistance level in [0, 1] in force now: the fraction of the field F_total applied."""
        return self._assistance.value

    @assistance.setter
    def assistance(self, level: float) -> None:
        self._assistance = LevelRamp(level, level)

    @property
    def compensation_level(self) -> float:
        """Level in [0, 1] in force now of the model compensation Y â."""
        return self._compensation.value

    @compensation_level.setter
    def compensation_level(self, level: float) -> None:
        self._compensation = LevelRamp(level, level)

    @property
    def assistance_target(self) -> float:
        """The assistance level last set (``assistance`` gets there by a ramp)."""
        return self._assistance.target

    @property
    def compensation_target(self) -> float:
        """The compensation level last set."""
        return self._compensation.target

    @property
    def effective_gains(self) -> FieldGains:
        """The gain set the field uses now (``gains`` is the target while a ramp runs)."""
        return self.gains if self._ramp is None else self._ramp.effective()

    @property
    def ramping(self) -> bool:
        """True while gains or levels are still on their way to the values last set."""
        return self._ramp is not None or self._assistance.ramping or self._compensation.ramping

    def ramp_gains(self, gains: FieldGains, duration: float) -> None:
        """Move to ``gains`` over ``duration`` [s] (``ramp.GainRamp``); raises if an n change is still ramping, or if
        ``gains`` ask a timing the path was not made for (``check_timing``: a constant speed on the whole step, a
        cadence above its highest)."""
        check_timing(gains, self.path)
        ramp = GainRamp(self.gains, gains, duration) if self._ramp is None else self._ramp.retarget(gains)
        self.gains = gains
        self._ramp = None if duration <= 0.0 else ramp

    def ramp_assistance(self, level: float, min_time: float) -> None:
        """Move the overall assistance level to ``level`` in [0, 1], taking at least ``min_time`` [s]."""
        if min_time <= 0.0:
            self.assistance = level
        else:
            self._assistance.time = min_time
            self._assistance.set(level)

    def ramp_compensation(self, level: float, min_time: float) -> None:
        """Move the compensation level to ``level`` in [0, 1], taking at least ``min_time`` [s]."""
        if min_time <= 0.0:
            self.compensation_level = level
        else:
            self._compensation.time = min_time
            self._compensation.set(level)

    @property
    def s(self) -> float | None:
        """Current phase σ [m] along the path (None before the first step)."""
        return self._s

    def set_mode(self, mode: Mode, true_theta: np.ndarray | None = None) -> None:
        """Switch mode at the next step; "known" needs the true a (given now or at construction)."""
        if mode not in CONTROL_MODES:
            raise InvalidParameter(f"mode must be one of {CONTROL_MODES}, got {mode!r}")
        if true_theta is not None:
            self._true_theta = np.array(true_theta, dtype=float)
        if mode == "known" and self._true_theta is None:
            raise InvalidParameter("mode 'known' needs the true parameter vector a (simulation only)")
        self.mode = mode

    def reset_phase(self) -> None:
        """Forget the phase: the next step projects globally (after the leg was moved)."""
        self._s = None

    def freeze(self) -> None:
        """Hold â where it is."""
        self.frozen = True

    def unfreeze(self) -> None:
        """Resume adaptation."""
        self.frozen = False

    def reset_adaptation(self, a_hat0: np.ndarray | None = None) -> None:
        """Restart adaptation from ``a_hat0`` (default: the initial estimate)."""
        self._a_hat = self._a_hat0.copy() if a_hat0 is None else _vector8(a_hat0, "a_hat0")

    def step(self, q: np.ndarray, qd: np.ndarray, dt: float, output_scale: float = 1.0) -> np.ndarray:
        """Torque for this sample [N·m], shape (2,); then σ, â and any ramps advance by ``dt`` [s].

        ``output_scale`` in [0, 1] scales the torque sent (the arming ramp); below 1, adaptation
        holds, as it does while ``torque_limit`` limits the torque. A non-finite state gives zero
        torque and leaves σ and â untouched. (The control loops run the law through the safety
        supervisor instead: ``safety.supervised_law``, with ``begin_sample`` and ``end_compiled_sample``.)
        """
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            self.check_period(dt)
            # Fail closed and say so: no output for this sample, the caller sees ``last is None``.
            self.saturated = False
            self._last, self._last_parts = None, None
            self.rejected_samples += 1
            return np.zeros(2)
        settings = self.begin_sample(dt, adapt=output_scale >= 1.0)
        out = control_law(q, qd, self._s, self.law_parameters(), settings)
        tau = out.tau * output_scale if output_scale < 1.0 else out.tau
        limit = self.torque_limit
        limited = limit is not None and bool(np.any(np.abs(tau) > limit))
        if limit is not None and limited:
            tau = np.clip(tau, -limit, limit)
        if not limited:
            euler_step(self._a_hat, out.a_hat_dot, dt, law_gains(self.gains).adaptation)
        self.end_sample(out, adapted=not limited)
        return tau

    def check_period(self, dt: float) -> None:
        """Raise unless ``dt`` is a finite positive sample period the gain set is stable at (checked once per value)."""
        if self._checked_rate != dt:
            if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
                raise InvalidParameter(f"dt must be a finite positive sample period [s], got {dt!r}")
            check_sampled(self.gains, 1.0 / dt)
            self._checked_rate = dt

    def begin_sample(self, dt: float, adapt: bool = True) -> ControlSettings:
        """The settings of a sample of ``dt`` [s] whose law runs: the ramps move first, so the sample uses (and
        its telemetry shows) the values it acted with. ``adapt`` False holds â for the sample."""
        self.check_period(dt)
        self._assistance.advance(dt)
        self._compensation.advance(dt)
        ramp = self._ramp
        if ramp is not None:
            ramp.advance(dt)
            if ramp.done:
                ramp = self._ramp = None
        blending = ramp is not None and ramp.blends_forces
        # The gains by identity: the cached settings hold them, so no other object can have their id meanwhile.
        key = (id(self.gains), self.mode, self.exact_frame, self.assistance, self.compensation_level,
               not self.frozen and adapt, self.max_phase_step, self.on_hardware)  # fmt: skip
        if ramp is None and self._settings is not None and self._settings[0] == key:
            return self._settings[1]  # nothing changed since the last sample: the same settings
        settings = ControlSettings(
            self.path,
            self.effective_gains,
            self.mode,
            self.exact_frame,
            field_scale=self.assistance,
            compensation_scale=self.compensation_level,
            adapt=not self.frozen and adapt,
            max_phase_step=self.max_phase_step,
            on_hardware=self.on_hardware,
            blend_from=ramp.start if blending else None,  # type: ignore[union-attr]  # blending implies a ramp
            blend=ramp.alpha if blending else 1.0,  # type: ignore[union-attr]  # blending implies a ramp
        )
        self._settings = (key, settings)
        return settings

    def end_sample(self, out: ControlOutput, adapted: bool) -> None:
        """Close a sample whose law gave ``out``: σ moves on; ``adapted`` says whether â was stepped (else the
        torque was held back by a limit, the arming ramp or a fault: ``saturated``)."""
        self._last, self._last_parts = out, None
        self.saturated = not adapted
        self._s = out.projection.s

    def end_compiled_sample(self, result: LawResult | np.ndarray, Y: np.ndarray, a_dot: np.ndarray,
                            adapted: bool) -> None:  # fmt: skip
        """``end_sample`` for a sample the compiled law computed (``law_kernel.LawResult``, or its fields as floats,
        its Y and â̇): its ``ControlOutput`` is built only when ``last`` is read (from these arrays as they are
        then: a loop that reuses them for its next law sample shows that one)."""
        self._last, self._last_parts = None, (result, Y, a_dot)
        self.saturated = not adapted
        self._s = float(result[2])  # LawResult.s

    @property
    def last(self) -> ControlOutput | None:
        """The last control-law output (τ before the limit in ``last.tau``); None after a rejected sample."""
        if self._last is None and self._last_parts is not None:
            result, Y, a_dot = self._last_parts
            if not isinstance(result, LawResult):
                result, Y, a_dot = LawResult(*(float(x) for x in result)), Y.copy(), a_dot.copy()
            self._last = law_output(result, self.path, Y, a_dot)
        return self._last

    @property
    def estimate(self) -> np.ndarray:
        """The estimate â itself (not a copy), which the sampled loops step in place; shape (8,)."""
        return self._a_hat


def _vector8(v: np.ndarray, name: str) -> np.ndarray:
    arr = np.array(v, dtype=float).reshape(-1)
    if arr.shape != (8,) or not np.all(np.isfinite(arr)):
        raise InvalidParameter(f"{name} must be 8 finite numbers, got {v!r}")
    return arr
