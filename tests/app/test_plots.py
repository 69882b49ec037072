"""The dashboard's plot data and texts (``exoffc_app.views.plots``; ``exoffc_app.server.banner_text``,
``estimates_text``).

Synthetic telemetry rows (``telemetry.OFFSETS``) with known signals; the expected values are
computed here from those signals, not by the functions under test.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from stand_ins import fake_status

from exoffc_app.server import banner_text, estimates_text
from exoffc_app.views.plots import (
    D_SCALE_FLOOR_MM,
    D_TITLE,
    POINTS,
    deviation_scale,
    deviation_title,
    hold_nan,
    last_cycle_angles,
    metrics_markdown,
    resample,
    time_series,
)
from exoffc_core.control.law import CONTROL_MODES
from exoffc_core.model.gait_data import normative_table
from exoffc_core.runtime.metrics import CycleMetrics
from exoffc_core.runtime.telemetry import (
    FLAG_DISARMED,
    FLAG_FAULT,
    FLAG_PAUSED,
    FLAG_RAMPING,
    FLAG_SATURATED,
    FLAG_STOP,
    OFFSETS,
    ROW_WIDTH,
    Telemetry,
)

PERIOD = 0.001


def rows(n: int, **fields) -> np.ndarray:
    """n telemetry rows, tick = 0..n−1, t = tick·T; ``fields`` are arrays of shape (n,) or (n, w) or constants."""
    h = np.zeros((n, ROW_WIDTH))
    h[:, OFFSETS["tick"]] = np.arange(n)[:, None]
    h[:, OFFSETS["t"]] = (np.arange(n) * PERIOD)[:, None]
    for name, value in fields.items():
        v = np.asarray(value, dtype=float)
        sl = OFFSETS[name]
        h[:, sl] = v.reshape(n, -1) if v.ndim else v
    return h


def snapshot(**fields) -> Telemetry:
    row = np.zeros(ROW_WIDTH)
    row[OFFSETS["tunnel_half_width"]] = 0.05
    row[OFFSETS["assistance"]] = 1.0
    row[OFFSETS["compensation"]] = 1.0
    row[OFFSETS["a_true"]] = np.nan
    for name, value in fields.items():
        row[OFFSETS[name]] = value
    return Telemetry(row)


# -- hold_nan and resample ----------------------------------------------------------------------
def test_hold_nan_holds_the_last_finite_value() -> None:
    nan = np.nan
    np.testing.assert_array_equal(hold_nan([1.0, nan, nan, 4.0, nan, -2.0, nan]), [1, 1, 1, 4, 4, -2, -2])
    # Before the first finite value: that first value (no jump from 0 at the start of a plot).
    np.testing.assert_array_equal(hold_nan([nan, nan, 3.0, nan]), [3, 3, 3, 3])
    np.testing.assert_array_equal(hold_nan([nan, nan]), [0, 0])
    np.testing.assert_array_equal(hold_nan([np.inf, 2.0, -np.inf]), [2, 2, 2])
    assert hold_nan(np.array([])).shape == (0,)
    y = np.array([1.0, nan])
    hold_nan(y)
    assert math.isnan(y[1]), "the input is not modified"


def test_resample_on_the_fixed_grid_exact_for_linear_data() -> None:
    """x = linspace(−T, 0, N) before the last sample; linear data come back exactly; the start padded."""
    t = np.arange(0, 3000) * PERIOD  # 3 s of data
    y = 2.0 * t + 1.0
    for window in (1.0, 10.0):
        x, r = resample(t, y, window)
        np.testing.assert_array_equal(x, np.linspace(-window, 0.0, POINTS))
        at = x + t[-1]
        expected = np.where(at < 0.0, 1.0, 2.0 * np.clip(at, 0, None) + 1.0)
        np.testing.assert_allclose(r, expected, rtol=0, atol=1e-9)
    x, r = resample(t, y, 10.0, n=11)
    assert len(x) == len(r) == 11
    assert r[0] == 1.0 and r[-1] == pytest.approx(y[-1])
    # No data: zeros on the grid.
    x, r = resample(np.array([]), np.array([]), 5.0)
    np.testing.assert_array_equal(x, np.linspace(-5.0, 0.0, POINTS))
    np.testing.assert_array_equal(r, 0.0)


def test_resample_holds_through_nan_rows() -> None:
    t = np.arange(0, 2000) * PERIOD
    y = t.copy()
    y[1000:1500] = np.nan  # paused: no controller output
    x, r = resample(t, y, 2.0, n=2001)
    at = x + t[-1]
    gap = (at >= 1.0) & (at < 1.499)
    np.testing.assert_allclose(r[gap], 0.999, atol=1e-9)  # the last value before the pause
    assert np.all(np.isfinite(r))


# -- time series --------------------------------------------------------------------------------
def test_time_series_shapes_units_and_values() -> None:
    n = 3000
    t = np.arange(n) * PERIOD
    d = 1e-3 * t  # [m]: 1 mm per second
    F = np.stack([10 * t, -5 * t], axis=1)
    tau = np.stack([t + 1, 2 * t], axis=1)
    a = np.outer(t, np.arange(1, 9))
    q = np.stack([np.pi - 0.1 * t, 0.2 * t], axis=1)  # thigh 0.1 rad/s forward of vertical, knee 0.2 rad/s
    h = rows(n, d=d, tunnel_half_width=0.025, F_total=F, tau=tau, a_hat=a, q=q)
    window = 2.0
    series = time_series(h, PERIOD, window)
    assert set(series) == {"d", "angles", "force", "torque", "estimates"}
    assert [len(series[k]) for k in ("d", "angles", "force", "torque", "estimates")] == [5, 3, 3, 3, 9]
    x = np.linspace(-window, 0.0, POINTS)
    at = x + t[-1]
    for k, arrays in series.items():
        np.testing.assert_array_equal(arrays[0], x)
        for arr in arrays:
            assert np.shape(arr) == (POINTS,), k
    _, d_mm, plus, minus, marked = series["d"]
    assert np.isnan(marked).all()  # no note or mark given
    np.testing.assert_allclose(d_mm, at, atol=1e-9)  # d [mm] = t [s] here
    np.testing.assert_allclose(plus, 25.0, atol=1e-12)  # ±D_t [mm]
    np.testing.assert_allclose(minus, -25.0, atol=1e-12)
    np.testing.assert_allclose(series["angles"][1], np.degrees(0.1 * at), atol=1e-9)  # thigh flexion [deg]
    np.testing.assert_allclose(series["angles"][2], np.degrees(0.2 * at), atol=1e-9)  # knee flexion [deg]
    np.testing.assert_allclose(series["force"][1], 10 * at, atol=1e-9)
    np.testing.assert_allclose(series["force"][2], -5 * at, atol=1e-9)
    np.testing.assert_allclose(series["torque"][1], at + 1, atol=1e-9)
    np.testing.assert_allclose(series["torque"][2], 2 * at, atol=1e-9)
    for i in range(8):
        np.testing.assert_allclose(series["estimates"][1 + i], (i + 1) * at, atol=1e-9)


def test_notes_and_marks_are_points_at_their_time_on_the_distance_plot() -> None:
    """A mark 1.5 s before the newest row shows at the grid point nearest −1.5 s; marks outside the window and
    after the newest row do not show."""
    n = 3000
    h = rows(n, d=np.zeros(n), tunnel_half_width=0.025)
    t_last = (n - 1) * PERIOD
    marked = time_series(h, PERIOD, 2.0, marks=[t_last - 1.5, t_last - 2.5, t_last + 0.5, t_last])["d"][4]
    x = np.linspace(-2.0, 0.0, POINTS)
    expected = {int(np.argmin(np.abs(x + 1.5))), POINTS - 1}
    assert set(np.flatnonzero(np.isfinite(marked))) == expected and np.all(marked[list(expected)] == 1.0)


def test_time_series_with_a_short_history_and_a_stride() -> None:
    """0.5 s of rows in a 10 s window: the start padded with the first value; a stride of 10 keeps the values."""
    n = 500
    t = np.arange(n) * PERIOD
    h = rows(n, d=0.002 + 1e-3 * t, tunnel_half_width=0.05)[::10]
    _, d_mm, plus, _, _ = time_series(h, PERIOD, 10.0)["d"]
    x = np.linspace(-10.0, 0.0, POINTS)
    at = x + t[::10][-1]
    np.testing.assert_allclose(d_mm, np.where(at < 0, 2.0, 2.0 + np.clip(at, 0, None)), atol=1e-9)
    np.testing.assert_allclose(plus, 50.0)


# -- the distance plot's scale ------------------------------------------------------------------


@pytest.mark.parametrize("peak_mm", [0.5, 2.0, 7.5, 30.0])
@pytest.mark.parametrize("tunnel_mm", [5.0, 25.0, 50.0, 100.0])
def test_the_distance_scale_holds_the_data_and_shows_the_tunnel_only_within_5x_the_peak(peak_mm, tunnel_mm) -> None:
    d = peak_mm * np.sin(np.linspace(0.0, 6.0, POINTS))
    d[17] = -peak_mm  # the peak reached on the negative side
    w = np.full(POINTS, tunnel_mm)
    half, in_range = deviation_scale(d, w)
    assert half >= peak_mm, "the y range holds every sample"
    assert in_range == (1.2 * tunnel_mm <= 5.0 * peak_mm)
    if in_range:
        assert half == pytest.approx(max(1.2 * peak_mm, 1.2 * tunnel_mm)) and half >= tunnel_mm
        assert deviation_title(tunnel_mm, True) == D_TITLE
    else:
        assert half == pytest.approx(1.2 * peak_mm)
        assert half <= 5.0 * peak_mm, "a wider tunnel does not flatten the data"
        assert f"±{tunnel_mm:.0f} mm is off this scale" in deviation_title(tunnel_mm, False)


def test_the_distance_scale_of_a_still_leg_and_of_no_data() -> None:
    assert deviation_scale(np.zeros(POINTS), np.full(POINTS, 50.0)) == (D_SCALE_FLOOR_MM, False)
    assert deviation_scale(np.full(POINTS, np.nan), np.full(POINTS, np.nan)) == (D_SCALE_FLOOR_MM, False)
    half, in_range = deviation_scale(np.array([np.nan, 3.0, -4.0]), np.array([4.0, np.nan, 4.0]))
    assert half == pytest.approx(4.8) and in_range


# -- the gait plot ------------------------------------------------------------------------------
PER_CYCLE = 500
"""Rows per synthetic gait cycle (phase step 1/500: every 2 % grid point is sampled exactly)."""


def thigh_deg(p):
    return 20.0 + 15.0 * np.cos(2 * np.pi * p)


def knee_deg(p, cycle=0):
    return 35.0 - 25.0 * np.cos(2 * np.pi * p) + 5.0 * np.cos(4 * np.pi * p) + 3.0 * cycle


def gait_history(cycles: float, start: float = 0.3, nan_rows: slice | None = None) -> np.ndarray:
    """Rows whose gait phase runs (start + k/PER_CYCLE) mod 1; q from the known thigh and knee of the cycle."""
    n = round(cycles * PER_CYCLE)
    k = np.arange(n) + round(start * PER_CYCLE)
    phase = (k % PER_CYCLE) / PER_CYCLE
    cycle = k // PER_CYCLE
    q = np.stack([np.pi - np.radians(thigh_deg(phase)), np.radians(knee_deg(phase, cycle))], axis=1)
    h = rows(n, gait_phase=phase, q=q)
    if nan_rows is not None:
        h[nan_rows, OFFSETS["gait_phase"]] = np.nan
    return h


def test_last_cycle_angles_needs_two_phase_wraps() -> None:
    grid = normative_table()["cycle_pct"]
    assert last_cycle_angles(gait_history(0.6), grid) is None  # no wrap
    assert last_cycle_angles(gait_history(1.5), grid) is None  # one wrap
    assert last_cycle_angles(rows(5, gait_phase=np.array([0.9, 0.95, 0.0, 0.9, 0.0])), grid) is None  # too few rows
    assert last_cycle_angles(rows(100, gait_phase=np.nan), grid) is None
    assert last_cycle_angles(gait_history(1.8), grid) is not None  # two wraps: one whole cycle


def test_last_cycle_angles_of_a_known_gait() -> None:
    """Hip = degrees(π − q1) + mean pelvic tilt at that phase; knee = degrees(q2); of the last whole cycle only."""
    table = normative_table()
    grid = table["cycle_pct"]
    # Cycles 0 (partial), 1, 2, 3 whole, 4 partial: the last whole one is cycle 3 (knee offset 9°).
    # Some paused rows (NaN phase) in cycle 2 change nothing of cycle 3.
    h = gait_history(4.5, start=0.3, nan_rows=slice(1200, 1230))
    hip, knee = last_cycle_angles(h, grid)
    assert hip.shape == knee.shape == grid.shape
    # The cycle's last row is at 99.8 %: the 100 % grid point takes the value there.
    pct = np.minimum(grid, 100.0 * (PER_CYCLE - 1) / PER_CYCLE)
    tilt = np.interp(pct, table["cycle_pct"], table["pelvic_tilt_deg"])
    np.testing.assert_allclose(hip, thigh_deg(pct / 100) + tilt, atol=1e-9)
    np.testing.assert_allclose(knee, knee_deg(pct / 100, cycle=3), atol=1e-9)
    assert np.ptp(tilt) > 1.0, "the tilt term is not a constant: a missing or misplaced tilt would show"


def test_last_cycle_angles_skips_paused_rows_inside_the_cycle() -> None:
    grid = normative_table()["cycle_pct"]
    h = gait_history(3.5, start=0.0)
    # Rows 1200..1300 (cycle 2, 40–60 %) paused: NaN phase, the leg held still (q not on the gait).
    h[1200:1300, OFFSETS["gait_phase"]] = np.nan
    h[1200:1300, OFFSETS["q"]] = [0.0, 0.0]
    _, knee = last_cycle_angles(h, grid)
    p = grid / 100.0
    outside = (grid < 40) | (grid > 60)
    np.testing.assert_allclose(knee[outside], knee_deg(p, cycle=2)[outside], atol=2e-3)
    # Inside the gap: interpolated between the samples either side, never the held q = 0.
    assert np.all(knee > 5.0)


def test_last_cycle_angles_ignores_a_phase_glitch_at_heel_strike() -> None:
    """A one-row backward glitch of the phase 10 rows after a wrap: not a gait cycle; the last whole one is cycle 2."""
    grid = normative_table()["cycle_pct"]
    h = gait_history(3.4, start=0.0)  # wraps at rows 500, 1000, 1500
    h[1510, OFFSETS["gait_phase"]] = 0.999
    out = last_cycle_angles(h, grid)
    if out is not None:
        pct = np.minimum(grid, 100.0 * (PER_CYCLE - 1) / PER_CYCLE)
        np.testing.assert_allclose(out[1], knee_deg(pct / 100, cycle=2), atol=1e-6)
    else:
        pytest.fail("a glitch after the last wrap hides the last whole cycle")


# -- metrics ------------------------------------------------------------------------------------
def cycle(k: int, rms: float, work: tuple[float, float], patient: tuple[float, float], ratio: float) -> CycleMetrics:
    return CycleMetrics(
        cycle=k, t_start=2.5 * k, duration=2.456, samples=2456, rms_abs_d=rms, peak_abs_d=3 * rms,
        fraction_in_tunnel=0.874, robot_positive_work=work, patient_positive_work=patient,
        assistance_ratio=ratio, a_hat_error=0.5, a_hat_error_relative=0.1,
    )  # fmt: skip


def test_metrics_markdown_without_cycles() -> None:
    assert metrics_markdown([]) == "No gait cycle completed yet."


def test_metrics_markdown_shows_the_numbers_in_their_units() -> None:
    cycles = [cycle(0, 0.0123, (1.25, 0.5), (3.0, 1.0), 0.3043), cycle(1, 0.0081, (0.75, 0.25), (2.0, 2.0), 0.2)]
    md = metrics_markdown(cycles)
    first, last = md.split("\n\n")[0], md
    # Last cycle: 2.46 s, 8.10 mm, 87 % in the tunnel, robot 1.0 J vs patient 4.0 J, 20 %.
    assert first.startswith("**Last cycle** (1): 2.46 s")
    for text in ("RMS |d| 8.10 mm", "87 % in the tunnel", "robot 1.0 J", "patient 4.0 J", "assistance ratio 20 %"):
        assert text in first, text
    # Trend from the first to the last cycle.
    assert "over 2 cycles: RMS |d| 12.30 → 8.10 mm" in last
    assert "robot work 1.8 → 1.0 J" in last
    assert "assistance ratio 30 → 20 %" in last
    # The table: newest first.
    table = [line for line in md.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert table == ["| 1 | 2.46 | 8.10 | 87 | 1.0 | 4.0 | 20 |", "| 0 | 2.46 | 12.30 | 87 | 1.8 | 4.0 | 30 |"]
    assert "[mm]" in md and "[J]" in md and "[%]" in md and "[s]" in md


def test_metrics_markdown_keeps_the_last_rows_only() -> None:
    cycles = [cycle(k, 0.001 * (k + 1), (1.0, 0.0), (1.0, 0.0), 0.5) for k in range(20)]
    md = metrics_markdown(cycles, max_rows=8)
    numbers = [int(line.split("|")[1]) for line in md.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert numbers == list(range(19, 11, -1))
    assert "over 20 cycles" in md


def test_banner_states() -> None:
    stopped = banner_text(snapshot(flags=FLAG_STOP | FLAG_FAULT | FLAG_DISARMED, t=12.34),
                          fake_status(fault="STOP pressed by client-2"))  # fmt: skip
    assert "STOPPED (latched)" in stopped and "STOP pressed by client-2" in stopped
    assert "RUNNING" not in stopped and "PAUSED" not in stopped
    fault = banner_text(snapshot(flags=FLAG_FAULT | FLAG_DISARMED), fake_status(fault="client lost"))
    assert "FAULT" in fault and "client lost" in fault and "STOPPED" not in fault
    paused = banner_text(snapshot(flags=FLAG_PAUSED, t=3.0), fake_status())
    assert "PAUSED" in paused and "RUNNING" not in paused and "STOPPED" not in paused
    disarmed = banner_text(snapshot(flags=FLAG_DISARMED), fake_status())
    assert "DISARMED" in disarmed and "RUNNING" not in disarmed
    running = banner_text(snapshot(flags=0, t=61.0), fake_status())
    assert "RUNNING" in running and "PAUSED" not in running and "STOPPED" not in running
    assert "adaptation holds" not in running


def test_the_banner_says_when_adaptation_holds_at_the_levels_set() -> None:
    """Mode adaptive (index 0): a compensation level below 100 % holds adaptation, and so does a field level below
    the gain set's floor (20 % by default); other modes learn nothing anyway, so the banner says nothing."""
    half = banner_text(snapshot(flags=0, compensation=0.5, mode=0), fake_status())
    assert "adaptation holds: the compensation level is below 100 %" in half
    low = banner_text(snapshot(flags=0, assistance=0.1, mode=0), fake_status())
    assert "adaptation holds: the field's level is below 20 %" in low
    assert "adaptation holds" not in banner_text(snapshot(flags=0, assistance=0.2, mode=0), fake_status())
    field_only = CONTROL_MODES.index("field_only")
    assert "adaptation holds" not in banner_text(snapshot(flags=0, compensation=0.5, mode=field_only), fake_status())


def test_banner_figures() -> None:
    text = banner_text(snapshot(d=-0.0123, tunnel_half_width=0.025, assistance=0.8, compensation=0.35,
                                flags=FLAG_SATURATED | FLAG_RAMPING), fake_status())  # fmt: skip
    assert "d now -12.3 mm" in text and "tunnel ±2.5 cm" in text
    assert "field" not in text and "Session time" not in text, "the levels and the time are the at-a-glance panel's"
    assert "torque limited" in text and "ramping" in text
    assert "d now —" in banner_text(snapshot(d=np.nan, flags=FLAG_PAUSED), fake_status())
    assert "torque limited" not in banner_text(snapshot(), fake_status())


def test_estimates_text_with_and_without_the_truth() -> None:
    a_hat = np.arange(1, 9) * 0.125
    truth = np.arange(1, 9) * 1.5
    with_truth = estimates_text(snapshot(a_hat=a_hat, a_true=truth))
    lines = with_truth.splitlines()
    assert "true a" in lines[0] and len(lines) == 2 + 8
    for i in range(8):
        assert lines[2 + i] == f"| a{i + 1} | {a_hat[i]:.4g} | {truth[i]:.4g} |"
    for a_true in (np.full(8, np.nan), np.r_[truth[:7], np.nan]):
        without = estimates_text(snapshot(a_hat=a_hat, a_true=a_true))
        lines = without.splitlines()
        assert "true" not in without and len(lines) == 2 + 8
        for i in range(8):
            assert lines[2 + i] == f"| a{i + 1} | {a_hat[i]:.4g} |"


# -- the gait plot's normative group ------------------------------------------------------------
def test_dashboard_gait_plot_uses_the_loops_speed_group() -> None:
    """Dashboard(speed_group="Fast"): the normative hip band of a browser's gait plot is the Fast group's."""
    from unittest import mock

    from exoffc_app.server import Dashboard
    from exoffc_core.runtime.clock import FakeClock
    from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop

    loop = build_loop(LoopConfig(history_seconds=1.0, speed_group="Fast"), clock=FakeClock())
    client = InThreadClient(loop, start=False)
    dashboard = Dashboard(client, port=0, speed_group="Fast")
    try:
        browser = mock.MagicMock()
        browser.client_id = 7
        dashboard._connect(browser)
        (call,) = [c for c in browser.gui.add_uplot.call_args_list if "gait cycle" in c.kwargs.get("title", "")]
        data = call.kwargs["data"]
        fast, free = normative_table("Fast"), normative_table("Free")
        assert not np.allclose(fast["hip_flexion_deg"], free["hip_flexion_deg"])  # the groups differ (by 4.5°)
        np.testing.assert_allclose(data[1], fast["hip_flexion_deg"] - fast["hip_flexion_sd_deg"])
        np.testing.assert_allclose(data[2], fast["hip_flexion_deg"] + fast["hip_flexion_sd_deg"])
    finally:
        dashboard.close()


def test_the_dashboard_draws_nothing_while_no_browser_is_connected() -> None:
    """No browser: the frame thread moves no scene and counts no frame, but keeps the status fresh; one
    browser connecting: the scene is drawn from the next frame on."""
    from unittest import mock

    from exoffc_app.server import Dashboard
    from exoffc_core.runtime.clock import FakeClock
    from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop

    loop = build_loop(LoopConfig(history_seconds=1.0), clock=FakeClock())
    loop.run_for(0.05)
    client = InThreadClient(loop, start=False)
    dashboard = Dashboard(client, port=0, frame_hz=30.0)
    dashboard.close()  # its own frame thread stopped: frames are driven here
    try:
        dashboard.scene.update = mock.MagicMock()
        dashboard.session.refresh = mock.MagicMock()
        for _ in range(60):
            dashboard.frame()
        assert dashboard.frames == 0 and dashboard.scene.update.call_count == 0
        assert dashboard.session.refresh.call_count == 60 // dashboard._every["status"]  # 5 Hz of 30 Hz frames
        browser = mock.MagicMock()
        browser.client_id = 3
        dashboard._connect(browser)
        dashboard.frame()
        assert dashboard.frames == 1 and dashboard.scene.update.call_count == 1
        dashboard._disconnect(browser)
        dashboard.frame()
        assert dashboard.frames == 1 and dashboard.scene.update.call_count == 1
    finally:
        client.close()


def test_the_scene_moves_at_its_own_rate_and_at_once_on_a_change_of_state() -> None:
    """Dashboard(frame_hz=10, scene_hz=2): the scene moves every 5th frame while the status keeps its 5 Hz;
    a change of the loop's flags (here a pause) moves it on the very next frame; a scene rate that is not
    positive or exceeds the frame rate is refused."""
    from unittest import mock

    from exoffc_app.server import Dashboard
    from exoffc_core.errors import InvalidParameter
    from exoffc_core.runtime.clock import FakeClock
    from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop
    from exoffc_core.runtime.telemetry import FLAG_PAUSED, OFFSETS, Telemetry

    loop = build_loop(LoopConfig(history_seconds=1.0), clock=FakeClock())
    loop.run_for(0.05)
    client = InThreadClient(loop, start=False)
    for bad in (0.0, -1.0, float("nan"), 10.5):
        with pytest.raises(InvalidParameter, match="scene rate"):
            Dashboard(client, port=0, frame_hz=10.0, scene_hz=bad)
    dashboard = Dashboard(client, port=0, frame_hz=10.0, scene_hz=2.0)
    dashboard.close()  # its own frame thread stopped: frames are driven here
    try:
        dashboard.scene.update = mock.MagicMock()
        dashboard.session.refresh = mock.MagicMock()
        browser = mock.MagicMock()
        browser.client_id = 3
        dashboard._connect(browser)
        # The panels are built on a stand-in of viser's client: only the scene's and the status's calls are counted.
        plots = mock.MagicMock(window_s=10.0)
        dashboard.browsers[3] = dataclasses.replace(dashboard.browsers[3], plots=plots)
        for _ in range(20):
            dashboard.frame()
        assert dashboard.frames == 20
        assert dashboard.scene.update.call_count == 4  # 2 Hz of 10 Hz frames
        assert dashboard.session.refresh.call_count == 10  # the status at its 5 Hz, whatever the scene's rate
        dashboard.frame()  # frame 20: a scene frame
        assert dashboard.scene.update.call_count == 5
        # The loop pauses right after it: the scene shows it on the next frame, not 5 frames later.
        row = np.array(client.latest().row)
        assert not int(row[OFFSETS["flags"]][0]) & FLAG_PAUSED
        row[OFFSETS["flags"]] = float(int(row[OFFSETS["flags"]][0]) | FLAG_PAUSED)
        with mock.patch.object(client, "latest", return_value=Telemetry(row)):
            dashboard.frame()  # frame 21: not a scene frame, but the state changed
            assert dashboard.scene.update.call_count == 6
            assert int(dashboard.scene.update.call_args.args[0].flags) & FLAG_PAUSED
            dashboard.frame()  # frame 22: the same state, not a scene frame
            assert dashboard.scene.update.call_count == 6
    finally:
        client.close()
