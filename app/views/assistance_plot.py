"""The session's assistance trajectory: the field level and the tracking of each gait cycle, catch cycles marked.

One uPlot per browser in the Progression tab, on a fixed grid of the last ``CYCLES`` cycles (x = cycles before
the last completed one, the start padded with the first cycle: the viser notes' fixed-grid rule). Series: the
field level [%] of each cycle (its mean), its RMS |d| [mm] on the right-hand axis, and the RMS |d| of the catch
cycles alone (points; NaN elsewhere).
"""

from __future__ import annotations

import math

import numpy as np
from viser import uplot

CYCLES = 120
"""Cycles the plot shows."""


def assistance_trajectory(cycles: list, n: int = CYCLES) -> tuple[np.ndarray, ...]:
    """(x, field level [%], RMS |d| [mm], catch cycles' RMS |d| [mm]) of the last ``n`` cycles on a fixed grid.

    ``cycles``: ``CycleMetrics`` oldest first. Before there are ``n`` the start repeats the first cycle's level
    and RMS (no catch mark); with none, every series is 0.
    """
    x = np.arange(-(n - 1), 1, dtype=float)
    if not cycles:
        z = np.zeros(n)
        return x, z, z.copy(), np.full(n, np.nan)
    last = cycles[-n:]
    level = np.array([100.0 * c.field_level for c in last])
    rms = np.array([1e3 * c.rms_abs_d for c in last])
    catch = np.array([1e3 * c.rms_abs_d if c.catch else math.nan for c in last])
    pad = n - len(last)
    return (
        x,
        np.concatenate([np.full(pad, level[0]), level]),
        np.concatenate([np.full(pad, rms[0]), rms]),
        np.concatenate([np.full(pad, np.nan), catch]),
    )


class AssistancePlot:
    """One browser's assistance-trajectory plot (build inside the tab it belongs to)."""

    def __init__(self, gui) -> None:
        x, *ys = assistance_trajectory([])
        series = (
            uplot.Series(label="cycles before the last"),
            uplot.Series(label="field level [%]", stroke="#1e78ff", width=2.0, scale="%"),
            uplot.Series(label="RMS |d| [mm]", stroke="#000000", width=1.0, scale="mm"),
            uplot.Series(label="catch cycle RMS |d| [mm]", stroke="#d62728", width=0.0, scale="mm",
                         points=uplot.Series_Points(show=True, size=7.0, fill="#d62728")),
        )  # fmt: skip
        self.handle = gui.add_uplot(
            data=(x, *ys), series=series, title="Assistance over the session: field level and tracking per cycle",
            scales={"x": uplot.Scale(time=False, range=(float(x[0]), 0.0)), "%": uplot.Scale(range=(0.0, 100.0)),
                    "mm": uplot.Scale(auto=True)},
            axes=(uplot.Axis(label="gait cycles before the last"), uplot.Axis(scale="%", label="field level [%]"),
                  uplot.Axis(scale="mm", side=1, label="RMS |d| [mm]", grid=uplot.Axis_Grid(show=False))),
            aspect=1.6,
        )  # fmt: skip
        self.shown = -1

    def show(self, cycles: list) -> None:
        """The plot of ``cycles`` (redrawn only when a cycle was added)."""
        if len(cycles) == self.shown:
            return
        self.shown = len(cycles)
        self.handle.data = tuple(np.asarray(a, dtype=np.float32) for a in assistance_trajectory(cycles))
