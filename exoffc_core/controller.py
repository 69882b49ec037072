"""``AdaptiveFFC``: the sampled-data controller, a thin stateful wrapper around ``adaptive.control_law``.

Each ``step(q, q̇, dt)`` evaluates the control law at the current phase and estimate, applies
the torque limit (reported, never silent: ``saturated``), then advances σ and â by one sample
(explicit Euler for â, box projection by clipping). Adaptation is held while the torque is
limited, while frozen, and in the non-adaptive modes.
"""

from __future__ import annotations

import math

import numpy as np

from .adaptive import MODES, ControlOutput, ControlSettings, Mode, control_law
from .errors import InvalidParameter
from .gains import FieldGains, check_sampled
from .gait_path import GaitPath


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
        if mode not in MODES:
            raise InvalidParameter(f"mode must be one of {MODES}, got {mode!r}")
        if mode == "known" and true_theta is None:
            raise InvalidParameter("mode 'known' needs true_theta (the true parameter vector a)")
        if torque_limit is not None and not (math.isfinite(torque_limit) and torque_limit > 0):
            raise InvalidParameter(f"torque_limit must be a finite positive torque [N·m], got {torque_limit!r}")
        self.path = path
        self.gains = gains if gains is not None else FieldGains()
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
        self.assistance = 1.0
        """Overall assistance level in [0, 1]: the fraction of the field F_total applied."""
        self.compensation_level = 1.0
        """Level of the model compensation Y â in [0, 1]."""
        self.saturated = False
        """True when the last torque was limited (adaptation held for that sample)."""
        self.last: ControlOutput | None = None
        """The last control-law output (τ before the limit in ``last.tau``); None after a rejected sample."""
        self.rejected_samples = 0
        """Samples refused for a non-finite state (zero torque was returned for each)."""

    @property
    def a_hat(self) -> np.ndarray:
        """Current estimate â, shape (8,) (a copy)."""
        return (self._true_theta if self.mode == "known" else self._a_hat).copy()

    @property
    def s(self) -> float | None:
        """Current phase σ [m] along the path (None before the first step)."""
        return self._s

    def set_mode(self, mode: Mode, true_theta: np.ndarray | None = None) -> None:
        """Switch mode at the next step; "known" needs the true a (given now or at construction)."""
        if mode not in MODES:
            raise InvalidParameter(f"mode must be one of {MODES}, got {mode!r}")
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

    def step(self, q: np.ndarray, qd: np.ndarray, dt: float) -> np.ndarray:
        """Torque for this sample [N·m], shape (2,); then σ and â advance by ``dt`` [s].

        A non-finite state gives zero torque and leaves σ and â untouched.
        """
        if self._checked_rate != dt:
            if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
                raise InvalidParameter(f"dt must be a finite positive sample period [s], got {dt!r}")
            check_sampled(self.gains, 1.0 / dt)
            self._checked_rate = dt
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            # Fail closed and say so: no output for this sample, the caller sees ``last is None``.
            self.saturated = False
            self.last = None
            self.rejected_samples += 1
            return np.zeros(2)
        settings = ControlSettings(
            self.path,
            self.gains,
            self.mode,
            self.exact_frame,
            field_scale=self.assistance,
            compensation_scale=self.compensation_level,
            adapt=not self.frozen,
            max_phase_step=self.max_phase_step,
        )
        a_used = self._true_theta if self.mode == "known" else self._a_hat
        out = control_law(q, qd, self._s, a_used, settings)
        self.last = out
        tau = out.tau
        self.saturated = False
        if self.torque_limit is not None and np.any(np.abs(tau) > self.torque_limit):
            tau = np.clip(tau, -self.torque_limit, self.torque_limit)
            self.saturated = True
        if not self.saturated:
            self._a_hat = self._clip_to_bounds(self._a_hat + dt * out.a_hat_dot)
        self._s = out.projection.s
        return tau

    def _clip_to_bounds(self, a: np.ndarray) -> np.ndarray:
        ad = self.gains.adaptation
        if ad.lower_bound is None or ad.upper_bound is None:
            return a
        return np.clip(a, ad.lower_bound, ad.upper_bound)


def _vector8(v: np.ndarray, name: str) -> np.ndarray:
    arr = np.array(v, dtype=float).reshape(-1)
    if arr.shape != (8,) or not np.all(np.isfinite(arr)):
        raise InvalidParameter(f"{name} must be 8 finite numbers, got {v!r}")
    return arr
