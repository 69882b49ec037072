"""A cycle's running sums, compiled: what ``metrics.CycleTracker`` adds for each telemetry row.

``accumulate`` is the one implementation of the per-row arithmetic of the cycle metrics
(``metrics`` module docstring); ``CycleTracker`` calls it for every row and reads the sums when a
cycle ends. The sums, ``SUMS`` floats: samples, Σ d², peak |d| (NaN sticks: a cycle with a NaN d
has no peak), samples inside the tunnel, the robot's positive work at hip and knee and the
patient's [J] (Σ max(τ q̇, 0) dt per joint), Σ field level, the rows that carry ``FLAG_CATCH``, and Σ
compensation level.
"""

from __future__ import annotations

import math

from exoffc_core.jit import njit
from exoffc_core.runtime.telemetry import FLAG_CATCH, OFFSETS

SAMPLES, SUM_D2, PEAK, IN_TUNNEL, ROBOT0, ROBOT1, PATIENT0, PATIENT1 = range(8)
LEVEL_SUM, CATCH_ROWS, COMPENSATION_SUM = range(8, 11)
SUMS = 11
"""Floats of a cycle's sums (the names above are their positions)."""
_D, _DT, _QD = OFFSETS["d"].start, OFFSETS["tunnel_half_width"].start, OFFSETS["qd"].start
_TAU, _TAU_P = OFFSETS["tau"].start, OFFSETS["tau_patient"].start
_LEVEL, _FLAGS = OFFSETS["assistance"].start, OFFSETS["flags"].start
_COMPENSATION = OFFSETS["compensation"].start


@njit
def accumulate(sums, last, row, dt):
    """Add one telemetry ``row`` standing for ``dt`` [s] to ``sums``, in place; ``last`` becomes a copy of it."""
    d = row[_D]
    ad = abs(d)
    sums[SAMPLES] += 1.0
    sums[SUM_D2] += d * d
    if ad > sums[PEAK] or math.isnan(ad):
        sums[PEAK] = ad
    if ad <= row[_DT]:
        sums[IN_TUNNEL] += 1.0
    for j in range(2):
        qd = row[_QD + j]
        p = row[_TAU + j] * qd  # the robot's power at joint j
        if p > 0.0:
            sums[ROBOT0 + j] += p * dt
        p = row[_TAU_P + j] * qd  # the patient's
        if p > 0.0:
            sums[PATIENT0 + j] += p * dt
    sums[LEVEL_SUM] += row[_LEVEL]
    if int(row[_FLAGS]) & FLAG_CATCH:
        sums[CATCH_ROWS] += 1.0
    sums[COMPENSATION_SUM] += row[_COMPENSATION]
    for i in range(row.shape[0]):
        last[i] = row[i]
