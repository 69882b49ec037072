"""The robot's drawing (``views.exoskeleton``), the camera's framing (``views.camera``) and the per-cycle trend
plots' data (``views.cycle_trends``): plain numbers, checked against what they must show."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoffc_app.views.camera import PANEL_PX, framing, free_width, leg_box, project
from exoffc_app.views.cycle_trends import CYCLES, MIN_SPAN, trend_grid, x_range
from exoffc_app.views.exoskeleton import (
    FOOT_RADIUS,
    FULL_COLOR,
    HALF_COLOR,
    IDLE_COLOR,
    MAX_GROWTH,
    actuator_look,
    ground_line,
    torque_fraction,
)
from exoffc_app.views.geometry import PathDrawing
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.runtime.metrics import CycleMetrics


def test_an_actuator_grows_and_reddens_with_its_torque_up_to_the_limit() -> None:
    assert actuator_look(0.0, 80.0) == (1.0, IDLE_COLOR)
    assert actuator_look(-40.0, 80.0) == (pytest.approx(1.0 + 0.5 * (MAX_GROWTH - 1.0)), HALF_COLOR)
    assert actuator_look(80.0, 80.0) == (pytest.approx(MAX_GROWTH), FULL_COLOR)
    assert actuator_look(500.0, 80.0) == actuator_look(80.0, 80.0), "past the limit it is drawn at the limit"
    sizes = [actuator_look(tau, 80.0)[0] for tau in np.linspace(0.0, 80.0, 9)]
    assert sizes == sorted(sizes) and len(set(sizes)) == 9
    reds = [actuator_look(tau, 80.0)[1][0] - actuator_look(tau, 80.0)[1][1] for tau in np.linspace(0.0, 80.0, 9)]
    assert reds == sorted(reds), "red over green never falls as |τ| rises"
    for bad in (math.nan, math.inf):
        assert torque_fraction(bad, 80.0) == 0.0 and torque_fraction(10.0, bad) == 0.0
    assert torque_fraction(10.0, 0.0) == 0.0


def default_points() -> np.ndarray:
    return PathDrawing.of(build_path(PathChoice(), 0.494, 0.405)).points


def test_the_ground_touches_the_foot_at_the_paths_lowest_point() -> None:
    pts = default_points()
    (a, b), = ground_line(pts, margin=0.3)  # fmt: skip
    assert a[2] == b[2] == pytest.approx(pts[:, 1].min() - FOOT_RADIUS)
    assert a[0] == pytest.approx(pts[:, 0].min() - 0.3) and b[0] == pytest.approx(pts[:, 0].max() + 0.3)


@pytest.mark.parametrize("window", [(1500, 950), (1920, 1080), (1280, 800), (1024, 768), (2560, 1440)])
def test_the_camera_frames_the_leg_in_the_part_the_panel_leaves_free(window: tuple[int, int]) -> None:
    width, height = window
    fov = math.radians(75.0)
    box = leg_box(default_points(), 0.2)
    position, look_at = framing(width, height, fov, box)
    free = free_width(width)
    assert free == width - PANEL_PX
    corners = [np.array([x, 0.0, z]) for x in box[:2] for z in box[2:]]
    cols, rows = zip(*(project(c, position, look_at, fov, width, height) for c in corners))
    assert min(cols) >= 0.0 and max(cols) <= free, "the leg's box lies left of the panel"
    assert min(rows) >= 0.0 and max(rows) <= height
    centre = (min(cols) + max(cols)) / 2
    assert centre == pytest.approx(free / 2, abs=1.0), "centred in the free part"
    assert max(max(cols) - min(cols), (max(rows) - min(rows)) * free / height) >= free / 1.31, "and filling it"


def test_a_narrow_window_is_framed_whole() -> None:
    width, height, fov = 600, 900, math.radians(75.0)
    assert free_width(width) == width
    box = leg_box(default_points(), 0.2)
    position, look_at = framing(width, height, fov, box)
    cols = [project(np.array([x, 0.0, box[2]]), position, look_at, fov, width, height)[0] for x in box[:2]]
    assert (min(cols) + max(cols)) / 2 == pytest.approx(width / 2, abs=1.0)


def metrics(k: int, rms: float) -> CycleMetrics:
    return CycleMetrics(
        cycle=k, t_start=float(k), duration=1.0, samples=1000, rms_abs_d=rms, peak_abs_d=2 * rms,
        fraction_in_tunnel=1.0, robot_positive_work=(1.0, 2.0), patient_positive_work=(0.5, 0.5),
        assistance_ratio=0.75, a_hat_error=0.0, a_hat_error_relative=0.0, field_level=0.6, compensation_level=0.3,
    )  # fmt: skip


def test_the_trends_sit_on_the_cycle_numbers_and_leave_gaps_for_missing_cycles() -> None:
    cycles = [metrics(k, 0.001 * (k + 1)) for k in (0, 1, 2, 4)]  # cycle 3 missing
    x, ys = trend_grid(cycles)
    assert len(x) == CYCLES and x[0] == 0.0 and x[-1] == CYCLES - 1
    (rms,) = ys["tracking"]
    np.testing.assert_allclose(rms[[0, 1, 2, 4]], [1.0, 2.0, 3.0, 5.0])
    assert np.isnan(rms[3]) and np.all(np.isnan(rms[5:]))
    robot, patient = ys["work"]
    assert robot[0] == 3.0 and patient[0] == 1.0
    field, compensation, share = ys["assistance"]
    assert (field[0], compensation[0], share[0]) == (pytest.approx(60.0), pytest.approx(30.0), 75.0)
    assert x_range(cycles, x) == (0.0, float(MIN_SPAN - 1)), "a young session is not squeezed to the left"


def test_the_trends_follow_the_newest_cycles() -> None:
    cycles = [metrics(k, 0.002) for k in range(500)]
    x, ys = trend_grid(cycles)
    assert (x[0], x[-1]) == (500 - CYCLES, 499) and not np.isnan(ys["tracking"][0]).any()
    assert x_range(cycles, x) == (500.0 - CYCLES, 499.0)
    x0, _ = trend_grid([])
    assert x_range([], x0) == (0.0, float(MIN_SPAN - 1))
