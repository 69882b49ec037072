"""The per-cycle trends of the Metrics tab as plots against the cycle number: tracking, work, assistance levels.

Three uPlots per browser on a fixed grid of the last ``CYCLES`` cycle numbers (the viser notes' fixed-grid rule:
the grid's length never changes; its x range is set with each update). Cycles that do not exist yet are NaN
(a gap). Series:
- tracking: RMS |d| per cycle [mm], with the RMS target [mm] as a line;
- work: the robot's and the patient's positive work per cycle [J] (hip + knee);
- assistance: the field and compensation levels of each cycle (their means) [%] and the robot's share of the
  positive work [%] (the assistance ratio).
"""

from __future__ import annotations

import math

import numpy as np
from viser import uplot

CYCLES = 200
"""Cycles the trend plots show (the newest)."""
MIN_SPAN = 20
"""Before there are ``CYCLES``, the x axis spans the cycles so far, at least this many."""


def x_range(cycles: list, x: np.ndarray) -> tuple[float, float]:
    """The x axis's range: the grid's first number to its newest cycle (at least ``MIN_SPAN`` wide, at most the
    grid), so a young session's cycles are not squeezed into the left of the plot."""
    newest = cycles[-1].cycle if cycles else x[0]
    return float(x[0]), float(min(x[-1], max(newest, x[0] + MIN_SPAN - 1)))


def trend_grid(cycles: list, n: int = CYCLES) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, ...]]]:
    """(x, the series of each plot) for the last ``n`` of ``cycles`` (``CycleMetrics`` oldest first).

    x holds the cycle numbers k − n + 1 … k of the newest cycle k (0 … n − 1 before there are n); a number
    without a cycle is NaN in every series. Units: mm, J, %.
    """
    last = cycles[-n:]
    top = last[-1].cycle if last else n - 1
    top = max(top, n - 1)
    x = np.arange(top - n + 1, top + 1, dtype=float)

    def series(value) -> np.ndarray:
        y = np.full(n, math.nan)
        for c in last:
            i = c.cycle - (top - n + 1)
            if 0 <= i < n:
                y[i] = value(c)
        return y

    return x, {
        "tracking": (series(lambda c: 1e3 * c.rms_abs_d),),
        "work": (series(lambda c: c.robot_positive_work_total), series(lambda c: c.patient_positive_work_total)),
        "assistance": (
            series(lambda c: 100.0 * c.field_level),
            series(lambda c: 100.0 * c.compensation_level),
            series(lambda c: 100.0 * c.assistance_ratio),
        ),
    }


class CycleTrends:
    """One browser's trend plots (build inside the tab they belong to)."""

    def __init__(self, gui) -> None:
        x, ys = trend_grid([])
        axis_x = uplot.Axis(label="gait cycle")

        def plot(key, title, labels, colors, y_label, extra=()):
            series = (
                (uplot.Series(label="cycle"),)
                + tuple(
                    uplot.Series(label=lab, stroke=c, width=2.0, points=uplot.Series_Points(show=True, size=4.0))
                    for lab, c in zip(labels, colors)
                )
                + tuple(extra)
            )
            data = (x, *ys[key], *([np.full(len(x), math.nan)] * len(extra)))
            return gui.add_uplot(
                data=data, series=series, title=title, scales={"x": uplot.Scale(time=False, range=x_range([], x))},
                axes=(axis_x, uplot.Axis(label=y_label)), aspect=2.0,
            )  # fmt: skip

        target = uplot.Series(label="RMS target [mm]", stroke="#2ca02c", width=1.0, dash=(6.0, 4.0))
        self.plots = {
            "tracking": plot("tracking", "Tracking per cycle: RMS |d| [mm]", ("RMS |d| [mm]",), ("#000000",),
                             "RMS |d| [mm]", (target,)),
            "work": plot("work", "Positive work per cycle [J] (hip + knee)", ("robot [J]", "patient [J]"),
                         ("#d62728", "#1e78ff"), "work [J]"),
            "assistance": plot("assistance", "Assistance per cycle [%]",
                               ("field level [%]", "compensation level [%]", "robot share of the work [%]"),
                               ("#1e78ff", "#9467bd", "#d62728"), "[%]"),
        }  # fmt: skip
        self.shown: tuple[int, float] = (-1, math.nan)

    def show(self, cycles: list, target_rms_d: float) -> None:
        """The plots of ``cycles`` with the RMS target ``target_rms_d`` [m] (redrawn when either changed)."""
        if (len(cycles), target_rms_d) == self.shown:
            return
        self.shown = (len(cycles), target_rms_d)
        x, ys = trend_grid(cycles)
        scales = {"x": uplot.Scale(time=False, range=x_range(cycles, x))}
        for key, handle in self.plots.items():
            series = ys[key] + ((np.full(len(x), 1e3 * target_rms_d),) if key == "tracking" else ())
            handle.data = tuple(np.asarray(a, dtype=np.float32) for a in (x, *series))
            handle.scales = scales
