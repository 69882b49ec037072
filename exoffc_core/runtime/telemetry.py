"""Telemetry out of the control loop: one immutable snapshot per tick and a ring buffer of the last N seconds.

A snapshot is a flat row of float64 (``FIELDS`` gives the layout), so the same bytes serve an
in-process ring and a shared-memory ring (``loop_process``). Readers never block the writer:
the ring is a seqlock, the writer bumps ``count`` after a row is complete and a reader that
finds its rows overwritten while copying simply copies again. Across processes this relies on
the stores of the row reaching memory before the store of ``count`` (true on x86-64's ordered
stores; a weakly ordered CPU such as ARM would need a fence there).
"""

from __future__ import annotations

import dataclasses

import numpy as np

FIELDS: tuple[tuple[str, int], ...] = (
    ("t", 1),            # loop clock [s] (simulated time for the simulated leg)
    ("tick", 1),         # tick number
    ("q", 2),            # joint angles used by the controller [rad]
    ("qd", 2),           # estimated joint rates [rad/s]
    ("foot", 2),         # foot P in frame 0 [m]
    ("p_d", 2),          # closest path point P_d [m]
    ("t_hat", 2),        # tangent t̂ at P_d
    ("n_hat", 2),        # normal n̂ at P_d
    ("d", 1),            # signed distance [m]
    ("s", 1),            # unwrapped phase σ along the path [m]
    ("gait_phase", 1),   # gait phase of P_d [0, 1)
    ("v_m", 2),          # (v_t, v_n) [m/s]
    ("F_total", 2),      # field (F_t, F_n) in O_p after the assistance level [N]
    ("F", 2),            # total task force Y â + F_total in O_p [N]; tau_cmd − Jᵀ R F is applied in joint space
                         # (the knee guard, and below the singularity fade the gravity compensation)
    ("tau", 2),          # torque sent to the plant [N·m]
    ("tau_cmd", 2),      # torque commanded before limits [N·m]
    ("tau_patient", 2),  # the simulated patient's own torque [N·m] (0 on hardware)
    ("a_hat", 8),        # estimate â
    ("a_true", 8),       # true a (simulation; NaN on hardware)
    ("mode", 1),         # index into control.law.CONTROL_MODES
    ("assistance", 1),   # overall assistance level [0, 1]
    ("tunnel_half_width", 1),  # D_t [m]
    ("flags", 1),        # bit field, see FLAG_*
    ("period", 1),       # measured wall period of this tick [s]
    ("period_error", 1), # wall period − nominal period [s]
    ("overruns", 1),     # ticks that started later than their deadline, so far
    ("compute", 1),      # wall time spent in this tick [s]
    ("speed_factor", 1), # achieved speed factor (simulated s per wall s) over the last second
    ("compensation", 1), # level of the model compensation Y â [0, 1]
    ("arm_scale", 1),    # arming ramp on the torque [0, 1] (0 disarmed)
    ("faults", 1),       # safety.Fault bits the supervisor found this tick
    ("latched", 1),      # safety.Fault bits latched (zero torque until reset, then Arm)
)  # fmt: skip

FLAG_PAUSED = 1
FLAG_FROZEN = 2
FLAG_SATURATED = 4
FLAG_FAULT = 8
FLAG_PUSHING = 16
FLAG_STOP = 32
"""STOP pressed and latched (FLAG_FAULT is set too)."""
FLAG_DISARMED = 64
FLAG_RAMPING = 128
"""Gains or levels are on their way to the values last set (``ramp``)."""
FLAG_CATCH = 256
"""A catch cycle runs at its reduced field level (``catch_cycles``): set from the catch cycle's second row to the
next cycle's first (the flags are computed before the tick's cycle bookkeeping); ``CycleMetrics.catch`` counts a
cycle most of whose rows carry it."""

OFFSETS: dict[str, slice] = {}
_o = 0
for _name, _w in FIELDS:
    OFFSETS[_name] = slice(_o, _o + _w)
    _o += _w
ROW_WIDTH = _o
"""Floats per snapshot row."""


@dataclasses.dataclass(frozen=True)
class Telemetry:
    """One tick, read-only. Arrays are views of a private copy of the row, marked read-only."""

    row: np.ndarray

    def __post_init__(self) -> None:
        row = np.array(self.row, dtype=float, copy=True)
        row.setflags(write=False)
        object.__setattr__(self, "row", row)

    def __getattr__(self, name: str):
        sl = OFFSETS.get(name)
        if sl is None:
            raise AttributeError(name)
        v = self.row[sl]
        return float(v[0]) if sl.stop - sl.start == 1 else v

    def flag(self, bit: int) -> bool:
        return bool(int(self.row[OFFSETS["flags"]][0]) & bit)


def ring_capacity(window_rows: int) -> int:
    """Slots a ring needs to serve ``window_rows`` rows while the writer runs on (window + slack)."""
    return window_rows + max(64, min(4096, window_rows // 4))


class TelemetryRing:
    """Ring of the last ``window_rows`` rows; one writer (the loop), any number of readers.

    The ring holds ``ring_capacity(window_rows)`` slots: the extra slots are where the writer
    goes on writing while a reader copies the window, so a reader rarely has to copy again.

    Args:
        window_rows: Rows readers can get (e.g. 60 s × 1 kHz); no more are ever returned.
        buffer: Optional preallocated array, shape (ring_capacity(window_rows), ROW_WIDTH) (shared memory).
        counter: Optional preallocated int64 array of shape (1,) holding the write count.
    """

    def __init__(self, window_rows: int, buffer: np.ndarray | None = None, counter: np.ndarray | None = None) -> None:
        if window_rows < 1:
            raise ValueError("window_rows must be ≥ 1")
        self.window_rows = window_rows
        capacity = ring_capacity(window_rows)
        self.capacity = capacity
        self._buf = np.full((capacity, ROW_WIDTH), np.nan) if buffer is None else buffer
        self._count = np.zeros(1, dtype=np.int64) if counter is None else counter

    @property
    def count(self) -> int:
        """Rows written since the start."""
        return int(self._count[0])

    def write(self, row: np.ndarray) -> None:
        """Append one row (writer only; never blocks)."""
        n = int(self._count[0])
        self._buf[n % self.capacity] = row
        self._count[0] = n + 1

    @property
    def buffer(self) -> np.ndarray:
        """The slots, shape (capacity, ROW_WIDTH): the writer fills ``buffer[next_slot()]`` and then ``publish``es."""
        return self._buf

    def next_slot(self) -> int:
        """The slot the next row goes to (writer only; readers see it once ``publish`` counts it)."""
        return int(self._count[0]) % self.capacity

    def publish(self) -> None:
        """Count the row written into ``next_slot()``: readers see it from now on (writer only)."""
        self._count[0] += 1

    def last_row(self) -> np.ndarray | None:
        """The newest row as the writer left it (writer only; None before the first), a copy."""
        n = int(self._count[0])
        return None if n == 0 else self._buf[(n - 1) % self.capacity].copy()

    def latest(self) -> Telemetry | None:
        """The newest complete snapshot, or None before the first tick."""
        for _ in range(100):
            n = int(self._count[0])
            if n == 0:
                return None
            row = self._buf[(n - 1) % self.capacity].copy()
            if int(self._count[0]) - n < self.capacity - 1:
                return Telemetry(row)
        raise RuntimeError("telemetry reader could not keep up with the writer")

    def history(self, rows: int | None = None, stride: int = 1) -> np.ndarray:
        """The last ``rows`` rows (the whole window if None), oldest first, shape (k, ROW_WIDTH): a copy.

        ``stride`` > 1 keeps every stride-th row, counted back from the newest (which is always kept).
        """
        if stride < 1:
            raise ValueError("stride must be ≥ 1")
        for _ in range(100):
            n = int(self._count[0])
            k = min(n, self.window_rows, self.window_rows if rows is None else rows)
            idx = np.arange(n - 1, n - k - 1, -stride)[::-1] % self.capacity
            out = self._buf[idx].copy()
            # The writer has since written (or is writing) slots n .. count: they must not reach
            # the copied slots n − k .. n − 1 of the ring, else copy again.
            if k == 0 or int(self._count[0]) - n <= self.capacity - k - 1:
                return out
        raise RuntimeError("telemetry reader could not keep up with the writer")

    def rows_since(self, start: int) -> tuple[int, np.ndarray]:
        """The rows counted ``start`` and later that the ring still holds, as (count of the first, rows), oldest
        first (a copy): a first count above ``start`` says the rows between were overwritten before this read."""
        for _ in range(100):
            n = int(self._count[0])
            first = min(max(int(start), n - self.window_rows), n)
            out = self._buf[np.arange(first, n) % self.capacity].copy()
            if first == n or int(self._count[0]) - n <= self.capacity - (n - first) - 1:
                return first, out
        raise RuntimeError("telemetry reader could not keep up with the writer")


def column(history: np.ndarray, name: str) -> np.ndarray:
    """One field of a history array: shape (k,) for scalars, (k, w) for vectors."""
    sl = OFFSETS[name]
    v = history[:, sl]
    return v[:, 0] if sl.stop - sl.start == 1 else v
