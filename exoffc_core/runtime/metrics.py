"""Per-gait-cycle metrics, computed incrementally from telemetry rows.

A gait cycle is one lap of the unwrapped phase σ (telemetry field ``s``) around the path, as in
``results``: cycle k spans the rows where σ lies in [σ₀ + k L, σ₀ + (k+1) L), σ₀ being the first
row's σ and L the path length. Only forward completions count: the cycle in progress is the
highest one σ has reached, so rows where σ falls back below a boundary it already crossed stay
in the later cycle. A jitter of σ around a boundary therefore counts one cycle, and backward
motion none.

Per cycle (rows i in the cycle, dt_i the step given with each row):

    rms_abs_d  = sqrt(mean_i d_i²)            peak_abs_d = max_i |d_i|
    fraction_in_tunnel = #{i : |d_i| ≤ D_t,i} / #rows
    W_robot,j   = Σ_i max(0, τ_j,i q̇_j,i) dt_i        (τ: torque sent to the plant)
    W_patient,j = Σ_i max(0, τ_patient,j,i q̇_j,i) dt_i
    assistance_ratio = ΣW_robot / (ΣW_robot + ΣW_patient)   (NaN when both are 0)
    a_hat_error = ‖â − a‖ at the cycle's last row, a_hat_error_relative = ‖â − a‖ / ‖a‖
    field_level = mean_i (field assistance level)_i;  catch: most of its rows carry FLAG_CATCH (a catch cycle)
    compensation_level = mean_i (model compensation level)_i

All quantities SI; the tracker does O(1) pure-Python float work per row and allocates no array.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading

import numpy as np

from exoffc_core.errors import InvalidParameter
from exoffc_core.runtime.metrics_kernel import (
    CATCH_ROWS,
    COMPENSATION_SUM,
    IN_TUNNEL,
    LEVEL_SUM,
    PATIENT0,
    PATIENT1,
    PEAK,
    ROBOT0,
    ROBOT1,
    SAMPLES,
    SUM_D2,
    SUMS,
    accumulate,
)
from exoffc_core.runtime.telemetry import OFFSETS, ROW_WIDTH

MAX_COMPLETED = 10_000
"""Completed cycles a tracker keeps (the oldest are forgotten first)."""

_T = OFFSETS["t"].start
_S = OFFSETS["s"].start
_A_HAT = OFFSETS["a_hat"].start
_A_TRUE = OFFSETS["a_true"].start
_N_A = OFFSETS["a_hat"].stop - OFFSETS["a_hat"].start


@dataclasses.dataclass(frozen=True, slots=True)
class CycleMetrics:
    """Figures of one completed gait cycle (plain Python floats)."""

    cycle: int
    """Cycle index k (0 for the lap that starts at σ₀)."""
    t_start: float
    """Loop time t of the cycle's first row [s]."""
    duration: float
    """t of the next cycle's first row − t_start [s]."""
    samples: int
    """Rows in the cycle."""
    rms_abs_d: float
    """RMS of the signed distance d over the cycle's rows [m]."""
    peak_abs_d: float
    """max |d| over the cycle [m] (NaN if any d was NaN)."""
    fraction_in_tunnel: float
    """Fraction of the cycle's rows with |d| ≤ D_t of that row, in [0, 1]."""
    robot_positive_work: tuple[float, float]
    """(hip, knee) Σ max(0, τ_j q̇_j) dt [J]."""
    patient_positive_work: tuple[float, float]
    """(hip, knee) Σ max(0, τ_patient,j q̇_j) dt [J]."""
    assistance_ratio: float
    """Robot / (robot + patient) total positive work, in [0, 1]; NaN when both are 0."""
    a_hat_error: float
    """‖â − a_true‖ at the cycle's last row (units of a); NaN when a_true is NaN (hardware)."""
    a_hat_error_relative: float
    """‖â − a_true‖ / ‖a_true‖ at the cycle's last row; NaN on hardware or when ‖a_true‖ = 0."""
    field_level: float = math.nan
    """Mean field assistance level over the cycle's rows, in [0, 1]."""
    catch: bool = False
    """A catch cycle (``runtime.catch_cycles``: run at a reduced field level, left out of the progression): most of
    its rows carry ``FLAG_CATCH``, so a recording gives the same (``cycles_from_history``)."""
    compensation_level: float = math.nan
    """Mean model compensation level over the cycle's rows, in [0, 1]."""

    @property
    def robot_positive_work_total(self) -> float:
        """Hip + knee robot positive work [J]."""
        return self.robot_positive_work[0] + self.robot_positive_work[1]

    @property
    def patient_positive_work_total(self) -> float:
        """Hip + knee patient positive work [J]."""
        return self.patient_positive_work[0] + self.patient_positive_work[1]


class CycleTracker:
    """Accumulates telemetry rows into ``CycleMetrics``, one row per control tick.

    ``update`` belongs to one thread (the loop); ``completed`` may be read from any thread.

    Args:
        path_length: L [m], the length of one lap of σ (> 0).
    """

    def __init__(self, path_length: float) -> None:
        if not (isinstance(path_length, (int, float)) and math.isfinite(path_length) and path_length > 0.0):
            raise InvalidParameter(f"path_length must be a finite length > 0 m, got {path_length!r}")
        self._L = float(path_length)
        self._completed: collections.deque[CycleMetrics] = collections.deque(maxlen=MAX_COMPLETED)
        self._lock = threading.Lock()
        self._last = np.zeros(ROW_WIDTH)  # last row of the cycle in progress, for â at the cycle's end
        self._next_index = 0
        self._anchor()

    @property
    def path_length(self) -> float:
        """L [m]."""
        return self._L

    @property
    def completed(self) -> list[CycleMetrics]:
        """Completed cycles so far, oldest first (at most the last ``MAX_COMPLETED``): a copy."""
        with self._lock:
            return list(self._completed)

    def reset(self, keep_completed: bool = False) -> None:
        """Forget the cycle in progress; the next row with a finite σ becomes the new σ₀.

        Args:
            keep_completed: Keep the completed cycles (numbering then goes on after the last one)
                instead of starting afresh at cycle 0.
        """
        if keep_completed:
            with self._lock:
                self._next_index = self._completed[-1].cycle + 1 if self._completed else 0
        else:
            with self._lock:
                self._completed.clear()
            self._next_index = 0
        self._anchor()

    def _anchor(self) -> None:
        self._s0 = math.nan
        self._k = 0
        self._begin(math.nan)

    def _begin(self, t: float) -> None:
        self._t_start = t
        self._sums = np.zeros(SUMS)

    def update(self, row: np.ndarray, dt: float) -> CycleMetrics | None:
        """Add one telemetry row.

        Rows before the first finite σ are ignored; a row whose σ is NaN joins the cycle in
        progress. If σ jumps more than one lap in one row, the skipped cycle indices are omitted.

        Args:
            row: Telemetry row, shape (ROW_WIDTH,) (see ``telemetry.FIELDS``); not kept.
            dt: Time step this row stands for [s] (the control period).

        Returns:
            The metrics of the cycle this row completes, else None.
        """
        s = row.item(_S)
        done = None
        if self._s0 != self._s0:  # not anchored yet
            if not math.isfinite(s):
                return None
            self._s0 = s
            self._begin(row.item(_T))
        else:
            x = (s - self._s0) / self._L
            if x >= self._k + 1 and x < math.inf:
                t = row.item(_T)
                done = self._finish(t)
                self._k = math.floor(x)
                self._begin(t)
        self._accumulate(row, dt)
        return done

    def _accumulate(self, row: np.ndarray, dt: float) -> None:
        accumulate(self._sums, self._last, row, dt)

    def _finish(self, t_next: float) -> CycleMetrics:
        last = self._last
        e2 = a2 = 0.0
        for i in range(_N_A):
            a = last.item(_A_TRUE + i)
            e = last.item(_A_HAT + i) - a
            e2 += e * e
            a2 += a * a
        err = math.sqrt(e2)
        norm_a = math.sqrt(a2)
        u = self._sums
        n = int(u[SAMPLES])
        w_robot, w_patient = (float(u[ROBOT0]), float(u[ROBOT1])), (float(u[PATIENT0]), float(u[PATIENT1]))
        robot = w_robot[0] + w_robot[1]
        patient = w_patient[0] + w_patient[1]
        total = robot + patient
        m = CycleMetrics(
            cycle=self._next_index + self._k,
            t_start=self._t_start,
            duration=t_next - self._t_start,
            samples=n,
            rms_abs_d=math.sqrt(float(u[SUM_D2]) / n),
            peak_abs_d=float(u[PEAK]),
            fraction_in_tunnel=float(u[IN_TUNNEL]) / n,
            robot_positive_work=w_robot,
            patient_positive_work=w_patient,
            assistance_ratio=robot / total if total > 0.0 else math.nan,
            a_hat_error=err,
            a_hat_error_relative=err / norm_a if norm_a > 0.0 else math.nan,
            field_level=float(u[LEVEL_SUM]) / n,
            catch=2 * float(u[CATCH_ROWS]) > n,
            compensation_level=float(u[COMPENSATION_SUM]) / n,
        )
        with self._lock:
            self._completed.append(m)
        return m


def cycles_from_history(history: np.ndarray, path_length: float, period: float) -> list[CycleMetrics]:
    """Metrics of every cycle completed in a telemetry history (offline; same rules as ``CycleTracker``).

    The cycle still in progress at the last row is not returned. Where σ restarts (down by more than half a lap
    from the last finite σ), the cycle in progress is dropped and counting starts afresh from there, as the loop's
    own tracker does when it restarts the phase.

    Args:
        history: Telemetry rows, oldest first, shape (N, ROW_WIDTH) (e.g. ``TelemetryRing.history()``
            or ``load_recording(...).rows``).
        path_length: L [m].
        period: Control period, the dt of every row [s] (> 0).

    Returns:
        One ``CycleMetrics`` per completed cycle, in order.
    """
    history = np.asarray(history, dtype=float)
    if history.ndim != 2 or history.shape[1] != ROW_WIDTH:
        raise InvalidParameter(f"history must have shape (N, {ROW_WIDTH}) (telemetry rows), got {history.shape}")
    if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0.0):
        raise InvalidParameter(f"period must be a finite time > 0 s, got {period!r}")
    tracker = CycleTracker(path_length)
    out = []
    s_last = math.nan  # the last finite σ
    for row in history:
        s = row.item(_S)
        # The loop restarts the unwrapped σ in [0, L) (and its tracker, ``loop_commands._restart_phase``) when the
        # law comes back after a disarm, a fault or a pose reset: σ down by more than half a lap from the last
        # finite one. (Walking backwards moves σ by millimetres a tick; a pause leaves it where it was.)
        if s < s_last - 0.5 * path_length:
            tracker.reset(keep_completed=True)
        if s == s:
            s_last = s
        m = tracker.update(row, float(period))
        if m is not None:
            out.append(m)
    return out
