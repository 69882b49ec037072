"""Per-cycle metrics against hand-computed cases (synthetic telemetry rows)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoffc_core.errors import InvalidParameter
from exoffc_core.runtime.metrics import MAX_COMPLETED, CycleMetrics, CycleTracker, cycles_from_history
from exoffc_core.runtime.telemetry import OFFSETS, ROW_WIDTH

L = 1.0
N = 8  # rows per cycle: s advances L / N per row (exact in binary)
DT = 0.125  # [s] (exact in binary)


def make_row(i: int, s: float | None = None, **fields: float | tuple | np.ndarray) -> np.ndarray:
    """Row i of a walk at constant speed: t = i DT, s = i L / N, D_t = 1 cm, a_true = a_hat = 1."""
    row = np.zeros(ROW_WIDTH)
    row[OFFSETS["t"]] = i * DT
    row[OFFSETS["tick"]] = i
    row[OFFSETS["s"]] = i * L / N if s is None else s
    row[OFFSETS["tunnel_half_width"]] = 0.01
    row[OFFSETS["a_hat"]] = 1.0
    row[OFFSETS["a_true"]] = 1.0
    for name, value in fields.items():
        row[OFFSETS[name]] = value
    return row


def run(rows: list[np.ndarray], tracker: CycleTracker | None = None) -> tuple[list[CycleMetrics], list[int]]:
    """Feed rows; return the completed metrics and the indices of the rows that completed them."""
    tracker = tracker or CycleTracker(L)
    out, at = [], []
    for i, row in enumerate(rows):
        m = tracker.update(row, DT)
        if m is not None:
            out.append(m)
            at.append(i)
    assert tracker.completed == out
    return out, at


def test_constant_speed_gives_cycles_of_known_duration() -> None:
    cycles, at = run([make_row(i) for i in range(5 * N + 1)])
    assert at == [N, 2 * N, 3 * N, 4 * N, 5 * N]
    assert [m.cycle for m in cycles] == [0, 1, 2, 3, 4]
    for k, m in enumerate(cycles):
        assert m.t_start == k * N * DT
        assert m.duration == N * DT
        assert m.samples == N


def test_cycles_are_counted_from_the_first_rows_s() -> None:
    s0 = -0.3
    rows = [make_row(i, s=s0 + i * L / N) for i in range(2 * N + 1)]
    _, at = run(rows)
    assert at == [N, 2 * N]


def test_constant_d_gives_rms_equal_peak() -> None:
    cycles, _ = run([make_row(i, d=0.002) for i in range(N + 1)])
    assert cycles[0].rms_abs_d == pytest.approx(0.002, rel=1e-15)
    assert cycles[0].peak_abs_d == 0.002
    assert cycles[0].fraction_in_tunnel == 1.0


def test_alternating_d_around_the_tunnel_edge() -> None:
    D_t, eps = 0.01, 1e-4
    # Per cycle of 8 rows: 2 just outside (±(D_t + ε)), 4 just inside (±(D_t − ε)), 2 at exactly ±D_t (inside).
    pattern = [D_t + eps, -(D_t - eps), D_t - eps, -D_t, -(D_t + eps), D_t - eps, -(D_t - eps), D_t]
    rows = [make_row(i, d=pattern[i % N], tunnel_half_width=D_t) for i in range(2 * N + 1)]
    cycles, at = run(rows)
    assert at == [N, 2 * N], "two cycles complete (the checks below run on each)"
    expected_rms = math.sqrt((2 * (D_t + eps) ** 2 + 4 * (D_t - eps) ** 2 + 2 * D_t**2) / 8)
    for m in cycles:
        assert m.fraction_in_tunnel == 6 / 8
        assert m.peak_abs_d == D_t + eps
        assert m.rms_abs_d == pytest.approx(expected_rms, rel=1e-14)


def test_tunnel_uses_the_half_width_of_each_tick() -> None:
    # Same d, D_t widened for the second half of the cycle: only those rows are inside.
    rows = [make_row(i, d=0.015, tunnel_half_width=0.01 if i % N < 6 else 0.02) for i in range(N + 1)]
    cycles, _ = run(rows)
    assert cycles[0].fraction_in_tunnel == 2 / 8


def test_positive_work_counts_only_positive_power() -> None:
    tau, qd, tau_patient = (10.0, -5.0), (2.0, 3.0), (1.0, 4.0)
    cycles, at = run([make_row(i, tau=tau, qd=qd, tau_patient=tau_patient) for i in range(3 * N + 1)])
    assert at == [N, 2 * N, 3 * N], "three cycles complete (the checks below run on each)"
    for m in cycles:
        assert m.robot_positive_work == pytest.approx((10.0 * 2.0 * DT * N, 0.0))  # knee power −15 W → 0
        assert m.patient_positive_work == pytest.approx((1.0 * 2.0 * DT * N, 4.0 * 3.0 * DT * N))
        assert m.assistance_ratio == pytest.approx(20.0 / (20.0 + 2.0 + 12.0))
        assert m.robot_positive_work_total == pytest.approx(20.0 * DT * N)
        assert m.patient_positive_work_total == pytest.approx(14.0 * DT * N)


def test_work_of_a_sign_changing_power() -> None:
    # Hip power +6 W on rows 0-2 of each cycle, −6 W on rows 3-7: W = 3 rows × 6 W × DT.
    rows = [make_row(i, tau=(3.0, 0.0), qd=(2.0 if i % N < 3 else -2.0, 0.0)) for i in range(N + 1)]
    cycles, _ = run(rows)
    assert cycles[0].robot_positive_work == (3 * 6.0 * DT, 0.0)
    assert cycles[0].patient_positive_work == (0.0, 0.0)
    assert cycles[0].assistance_ratio == 1.0


def test_assistance_ratio_is_nan_without_any_positive_work() -> None:
    cycles, _ = run([make_row(i, tau=(-1.0, 0.0), qd=(1.0, 1.0)) for i in range(N + 1)])
    assert math.isnan(cycles[0].assistance_ratio)


def test_a_hat_error_at_the_cycle_end() -> None:
    a_true = np.full(8, 2.0)
    rows = []
    for i in range(N + 1):
        # Wrong by far early in the cycle; at the cycle's last row (i = N − 1) off by (3, 4, 0 ...).
        a_hat = a_true + (np.r_[3.0, 4.0, np.zeros(6)] if i == N - 1 else 100.0)
        rows.append(make_row(i, a_hat=a_hat, a_true=a_true))
    cycles, _ = run(rows)
    assert cycles[0].a_hat_error == 5.0
    assert cycles[0].a_hat_error_relative == pytest.approx(5.0 / math.sqrt(8 * 4.0), rel=1e-15)


def test_a_hat_error_is_nan_on_hardware() -> None:
    cycles, _ = run([make_row(i, a_true=np.nan) for i in range(N + 1)])
    assert math.isnan(cycles[0].a_hat_error)
    assert math.isnan(cycles[0].a_hat_error_relative)


def test_relative_error_is_nan_for_a_zero_true_vector() -> None:
    cycles, _ = run([make_row(i, a_true=0.0, a_hat=1.0) for i in range(N + 1)])
    assert cycles[0].a_hat_error == pytest.approx(math.sqrt(8.0))
    assert math.isnan(cycles[0].a_hat_error_relative)


def test_backward_steps_do_not_complete_a_cycle() -> None:
    s = [0.0, 0.5, 0.9, 0.3, -0.5, 0.2, 0.95, 0.6, 0.99]
    cycles, _ = run([make_row(i, s=v) for i, v in enumerate(s)])
    assert cycles == []


def test_backward_then_forward_again_counts_one_cycle_per_new_lap() -> None:
    s = [0.0, 0.5, 1.0, 0.5, 0.0, 0.5, 1.0, 1.5, 2.0]  # crosses 1 twice, then reaches 2 for the first time
    cycles, at = run([make_row(i, s=v) for i, v in enumerate(s)])
    assert at == [2, 8]
    assert [m.cycle for m in cycles] == [0, 1]
    assert cycles[0].samples == 2
    assert cycles[1].samples == 6  # rows 2-7: those that fell back below 1 stay in cycle 1
    assert cycles[1].duration == (8 - 2) * DT


def test_jitter_around_the_boundary_counts_one_cycle() -> None:
    s = [0.0, 0.5, 0.99, 1.01, 0.99, 1.01, 0.99, 1.0, 0.999, 1.01, 1.5]
    cycles, at = run([make_row(i, s=v) for i, v in enumerate(s)])
    assert at == [3]
    assert len(cycles) == 1


def test_a_jump_over_several_laps_completes_one_cycle() -> None:
    s = [0.0, 0.5, 3.2, 3.7, 4.0]
    cycles, at = run([make_row(i, s=v) for i, v in enumerate(s)])
    assert at == [2, 4]
    assert [m.cycle for m in cycles] == [0, 3]


def test_rows_before_a_finite_s_are_ignored_and_nan_s_joins_the_cycle() -> None:
    rows = [make_row(0, s=np.nan, d=1.0)] + [make_row(i, d=0.002) for i in range(1, N + 2)]
    rows[4][OFFSETS["s"]] = np.nan
    cycles, at = run(rows)
    assert at == [N + 1]  # s0 = s of row 1
    assert cycles[0].samples == N
    assert cycles[0].peak_abs_d == 0.002


def test_nan_d_makes_rms_and_peak_nan() -> None:
    rows = [make_row(i, d=np.nan if i == 3 else 0.001) for i in range(N + 1)]
    cycles, _ = run(rows)
    assert math.isnan(cycles[0].rms_abs_d)
    assert math.isnan(cycles[0].peak_abs_d)
    assert cycles[0].fraction_in_tunnel == 7 / 8


def test_metrics_are_plain_python_numbers() -> None:
    (m,), _ = run([make_row(i, d=0.001, tau=(1.0, 1.0), qd=(1.0, 1.0)) for i in range(N + 1)])
    for name in ("t_start", "duration", "rms_abs_d", "peak_abs_d", "fraction_in_tunnel", "assistance_ratio"):
        assert type(getattr(m, name)) is float, name
    assert all(type(w) is float for w in m.robot_positive_work + m.patient_positive_work)
    assert type(m.cycle) is int


def test_tracker_does_not_keep_the_callers_row() -> None:
    tracker = CycleTracker(L)
    row = np.zeros(ROW_WIDTH)  # one buffer reused by the caller, as the loop does
    result = None
    for i in range(N + 1):
        row[:] = make_row(i, a_true=2.0, a_hat=2.0 if i < N else 50.0)
        result = tracker.update(row, DT)
    assert result is not None and result.a_hat_error == 0.0


def test_completed_is_bounded() -> None:
    tracker = CycleTracker(L)
    for i in range(MAX_COMPLETED + 6):
        tracker.update(make_row(i, s=float(i)), DT)  # every row completes one cycle
    done = tracker.completed
    assert len(done) == MAX_COMPLETED
    assert done[0].cycle == 5 and done[-1].cycle == MAX_COMPLETED + 4


def test_reset_starts_afresh_at_the_next_row() -> None:
    tracker = CycleTracker(L)
    run([make_row(i) for i in range(N + 4)], tracker)
    tracker.reset()
    assert tracker.completed == []
    cycles, at = run([make_row(i, s=10.3 + i * L / N) for i in range(N + 1)], tracker)
    assert at == [N] and cycles[0].cycle == 0 and cycles[0].samples == N


def test_reset_keeping_completed_numbers_on() -> None:
    tracker = CycleTracker(L)
    first, _ = run([make_row(i) for i in range(2 * N + 3)], tracker)
    tracker.reset(keep_completed=True)
    for i in range(N + 1):
        tracker.update(make_row(i, s=-4.0 + i * L / N), DT)
    assert [m.cycle for m in tracker.completed] == [0, 1, 2]
    assert tracker.completed[:2] == first


def test_cycles_from_history_matches_the_tracker() -> None:
    rows = [make_row(i, d=0.001 * (i % 5), tau=(1.0, -2.0), qd=(0.5, -0.5)) for i in range(4 * N + 3)]
    offline = cycles_from_history(np.stack(rows), L, DT)
    online, _ = run(rows)
    assert offline == online and len(offline) == 4


def test_cycles_from_history_starts_afresh_where_the_loop_restarted_the_phase() -> None:
    """A fault: 3.5 laps, rows without the law (σ NaN), then σ restarted near 0 for 2.3 laps. The loop resets its
    tracker there (keeping the completed cycles); offline, the drop of σ says so: 3 + 2 cycles, as the loop."""
    before = [make_row(i) for i in range(int(3.5 * N))]
    gap = [make_row(len(before) + i, s=np.nan) for i in range(5)]
    after = [make_row(len(before) + len(gap) + i, s=0.1 + i * L / N) for i in range(int(2.3 * N))]
    rows = before + gap + after
    tracker = CycleTracker(L)
    live = []
    for i, row in enumerate(rows):
        if i == len(before) + len(gap):
            tracker.reset(keep_completed=True)  # the loop's _restart_phase
        m = tracker.update(row, DT)
        if m is not None:
            live.append(m)
    offline = cycles_from_history(np.stack(rows), L, DT)
    assert offline == live and [m.cycle for m in offline] == [0, 1, 2, 3, 4]
    assert offline[3].t_start == (len(before) + len(gap)) * DT


def test_cycles_from_history_goes_on_through_a_pause() -> None:
    """Paused, the law does not run (σ NaN) and σ resumes where it was: the cycle in progress goes on."""
    rows = [make_row(i) for i in range(2 * N)] + [make_row(2 * N + i, s=np.nan) for i in range(6)]
    rows += [make_row(2 * N + 6 + i, s=(2 * N + i) * L / N) for i in range(N + 1)]
    offline = cycles_from_history(np.stack(rows), L, DT)
    online, _ = run(rows)
    assert offline == online and len(offline) == 3


@pytest.mark.parametrize("length", [0.0, -1.0, math.nan, math.inf])
def test_path_length_must_be_positive_raises(length: float) -> None:
    with pytest.raises(InvalidParameter, match="path_length"):
        CycleTracker(length)


def test_history_shape_raises() -> None:
    with pytest.raises(InvalidParameter, match="shape"):
        cycles_from_history(np.zeros((3, ROW_WIDTH - 1)), L, DT)


def test_history_period_raises() -> None:
    with pytest.raises(InvalidParameter, match="period"):
        cycles_from_history(np.zeros((3, ROW_WIDTH)), L, 0.0)


def test_levels_are_the_means_over_the_cycles_rows() -> None:
    """Field and compensation levels ramping linearly within each cycle: each cycle's level is that ramp's mean."""
    rows = [make_row(i, assistance=(i % N) / (N - 1), compensation=1.0 - 0.5 * (i // N)) for i in range(2 * N + 1)]
    cycles, _ = run(rows)
    assert [c.field_level for c in cycles] == pytest.approx([0.5, 0.5])
    assert [c.compensation_level for c in cycles] == pytest.approx([1.0, 0.5])
