"""Live plots (viser's uPlot) and the clinician's gait plot, built per client; their data computed once per update.

uPlot needs a fixed x grid (see the viser notes): every time plot is on x = linspace(−T, 0, N)
seconds before now, the data resampled onto it; before the session has T seconds, the start is
padded with the first value. Rows without a controller output (paused, stopped) hold the last value.

The distance plot is scaled to its data (``deviation_scale``): a 2 mm error in a ±50 mm tunnel is not a
flat line. The tunnel's ±D_t lines are in range when showing them keeps the scale within 5× the data's
peak; otherwise the title says the tunnel is off the scale.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from viser import uplot

from exoffc_core.model.gait_data import hip_flexion_from_thigh, normative_table
from exoffc_core.runtime.telemetry import column

D_SCALE_FLOOR_MM = 0.2
"""The distance plot's smallest half-range [mm] (a still leg's sub-millimetre noise is not magnified)."""
D_SCALE_MARGIN = 1.2
"""The half-range is this × the window's peak |d| (or × D_t when the tunnel's lines are in range)."""
D_SCALE_MAX_FACTOR = 5.0
"""The tunnel's lines are drawn only while the half-range they need is at most this × the peak |d|."""
D_TITLE = "Distance d [mm] to the path, in the tunnel ±D_t"
POINTS = 300
"""Points per time plot."""
WINDOWS_S = ("5", "10", "30", "60")
MARK_COLOR = "#7a1fa2"
"""The notes' and marks' points on the distance plot."""
PALETTE = ("#1e78ff", "#ff8c00", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f")


def hold_nan(y: np.ndarray) -> np.ndarray:
    """Replace NaN by the last finite value before it (leading NaN: the first finite value; all NaN: 0)."""
    y = np.array(y, dtype=float)
    ok = np.isfinite(y)
    if not ok.any():
        return np.zeros_like(y)
    idx = np.where(ok, np.arange(len(y)), 0)
    np.maximum.accumulate(idx, out=idx)
    out = y[idx]
    out[: np.argmax(ok)] = y[np.argmax(ok)]
    return out


def resample(t: np.ndarray, y: np.ndarray, window: float, n: int = POINTS) -> tuple[np.ndarray, np.ndarray]:
    """y(t) on the grid x = linspace(−window, 0, n) relative to the last t (padded at the start)."""
    x = np.linspace(-window, 0.0, n)
    if len(t) == 0:
        return x, np.zeros(n)
    return x, np.interp(x + t[-1], t, hold_nan(y))


def time_series(history: np.ndarray, period: float, window: float,
                marks: Sequence[float] = ()) -> dict[str, tuple[np.ndarray, ...]]:  # fmt: skip
    """The data of every time plot over the last ``window`` [s] of telemetry rows. ``marks``: the loop times [s]
    of the session's notes and marks; the distance plot's last series is 1 at the grid point nearest each one in
    the window and NaN elsewhere (``PlotsPanel.show`` puts the points at the top of the plot)."""
    t = column(history, "tick") * period
    x = np.linspace(-window, 0.0, POINTS)
    marked = np.full(POINTS, np.nan)
    if len(t):
        rel = np.asarray(marks, dtype=float) - t[-1]
        rel = rel[(rel >= -window) & (rel <= 0.0)]
        marked[np.rint((rel + window) / window * (POINTS - 1)).astype(int)] = 1.0

    def r(y):
        return resample(t, y, window)[1]

    d_mm = r(column(history, "d") * 1e3)
    w_mm = r(column(history, "tunnel_half_width") * 1e3)
    F, tau, a = column(history, "F_total"), column(history, "tau"), column(history, "a_hat")
    q = column(history, "q")
    return {
        "d": (x, d_mm, w_mm, -w_mm, marked),
        "angles": (x, r(np.degrees(np.pi - q[:, 0])), r(np.degrees(q[:, 1]))),
        "force": (x, r(F[:, 0]), r(F[:, 1])),
        "torque": (x, r(tau[:, 0]), r(tau[:, 1])),
        "estimates": (x, *(r(a[:, i]) for i in range(8))),
    }


def deviation_scale(d_mm: np.ndarray, w_mm: np.ndarray) -> tuple[float, bool]:
    """(half-range [mm], whether the ±D_t lines are in range) of the distance plot for its data.

    The half-range is ``D_SCALE_MARGIN`` × the peak |d| (at least ``D_SCALE_FLOOR_MM``), widened to
    ``D_SCALE_MARGIN`` × D_t when that stays within ``D_SCALE_MAX_FACTOR`` × the peak: the y range always holds the
    data, and the tunnel's lines only when they do not flatten it.
    """
    d, w = np.abs(np.asarray(d_mm, dtype=float)), np.asarray(w_mm, dtype=float)
    d, w = d[np.isfinite(d)], w[np.isfinite(w)]
    peak = float(d.max()) if len(d) else 0.0
    half = max(D_SCALE_MARGIN * peak, D_SCALE_FLOOR_MM)
    tunnel = float(w.max()) if len(w) else math.inf
    with_band = max(half, D_SCALE_MARGIN * tunnel)
    if with_band <= max(D_SCALE_MAX_FACTOR * peak, D_SCALE_FLOOR_MM):
        return with_band, True
    return half, False


def deviation_title(tunnel_mm: float, in_range: bool) -> str:
    """The distance plot's title: the tunnel's half-width, and when it is off the scale, a marker saying so."""
    if in_range or not math.isfinite(tunnel_mm):
        return D_TITLE
    return f"Distance d [mm] to the path · tunnel ±{tunnel_mm:.0f} mm is off this scale (↕ beyond the edges)"


def last_cycle_angles(
    history: np.ndarray, grid: np.ndarray, speed_group: str = "Free"
) -> tuple[np.ndarray, np.ndarray] | None:
    """Hip (thigh + mean pelvic tilt) and knee flexion [deg] of the last whole gait cycle, on ``grid`` [% cycle].

    A cycle runs between two wraps of the gait phase of P_d (from near 1 back to near 0).
    """
    phase = column(history, "gait_phase")
    ok = np.isfinite(phase)
    idx = np.flatnonzero(ok)
    if len(idx) < 10:
        return None
    p = phase[idx]
    wraps = idx[1:][np.diff(p) < -0.5]
    # The newest stretch between two wraps that covers the cycle (a glitch of the phase near heel
    # strike makes a short stretch that does not: skip it).
    for a, b in zip(wraps[-2::-1], wraps[:0:-1]):
        rows = history[a:b]
        ph = column(rows, "gait_phase")
        keep = np.isfinite(ph)
        if keep.sum() < 10:
            continue
        ph, q = ph[keep] * 100.0, column(rows, "q")[keep]
        order = np.argsort(ph)
        gaps = np.diff(np.concatenate([ph[order], [ph[order][0] + 100.0]]))
        if gaps.max() <= 50.0:  # a pause leaves a gap; a glitch leaves almost the whole cycle empty
            break
    else:
        return None
    hip = np.degrees(hip_flexion_from_thigh(q[order, 0], ph[order], speed_group))
    knee = np.degrees(q[order, 1])
    return np.interp(grid, ph[order], hip), np.interp(grid, ph[order], knee)


class PlotsPanel:
    """One browser's plots tab."""

    def __init__(self, gui, speed_group: str = "Free") -> None:
        self.speed_group = speed_group
        self.window = gui.add_dropdown("Plot window [s]", WINDOWS_S, initial_value="10")
        empty = np.linspace(-10.0, 0.0, POINTS)
        z = np.zeros(POINTS)
        axis_x = uplot.Axis(label="time before now [s]")

        def plot(title, labels, colors, bands=None, extra=()):
            series = (
                (uplot.Series(label="t [s]"),)
                + tuple(uplot.Series(label=lab, stroke=c, width=1.5) for lab, c in zip(labels, colors))
                + tuple(extra)
            )
            labels = (*labels, *(s["label"] for s in extra))
            return gui.add_uplot(
                data=(empty, *([z] * len(labels))), series=series, title=title, bands=bands,
                scales={"x": uplot.Scale(time=False, range=(-10.0, 0.0))}, axes=(axis_x, uplot.Axis()), aspect=1.6,
            )  # fmt: skip

        self.plots = {
            "d": plot(D_TITLE, ("d [mm]", "+D_t [mm]", "−D_t [mm]"), ("#000000", "#2ca02c", "#2ca02c"),
                      extra=(uplot.Series(label="notes and marks", stroke=MARK_COLOR, width=0,
                                          points=uplot.Series_Points(show=True, size=10, fill=MARK_COLOR)),)),
            "angles": plot("Joint angles [deg]", ("thigh from vertical, flexion + [deg]", "knee flexion [deg]"),
                           ("#08519c", "#a63603")),
            "force": plot("Field force [N]", ("F_t [N]", "F_n [N]"), ("#1e78ff", "#ff8c00")),
            "torque": plot("Joint torque [N·m]", ("τ1 hip [N·m]", "τ2 knee [N·m]"), PALETTE[2:4]),
            "estimates": plot("Estimates â (a1–a4 [kg·m²], a5–a8 [N·m])", tuple(f"â{i + 1}" for i in range(8)),
                              PALETTE),
        }  # fmt: skip
        table = normative_table(speed_group)
        self.grid = table["cycle_pct"]
        hip, hsd = table["hip_flexion_deg"], table["hip_flexion_sd_deg"]
        knee, ksd = table["knee_flexion_deg"], table["knee_flexion_sd_deg"]
        self.normative = (hip - hsd, hip + hsd, knee - ksd, knee + ksd)
        labels = (
            "hip −1 SD",
            "hip +1 SD",
            "knee −1 SD",
            "knee +1 SD",
            "hip, last cycle [deg]",
            "knee, last cycle [deg]",
        )
        colors = ("#9ecae1", "#9ecae1", "#fdae6b", "#fdae6b", "#08519c", "#a63603")
        series = (uplot.Series(label="% gait cycle"),) + tuple(
            uplot.Series(label=lab, stroke=c, width=2.0 if "last" in lab else 1.0) for lab, c in zip(labels, colors)
        )
        self.gait = gui.add_uplot(
            data=(self.grid, *self.normative, hip, knee), series=series,
            title="Hip and knee flexion [deg] vs % gait cycle (normative mean ± 1 SD)",
            bands=(uplot.Band(series=(2, 1), fill="rgba(158,202,225,0.3)"),
                   uplot.Band(series=(4, 3), fill="rgba(253,174,107,0.3)")),
            scales={"x": uplot.Scale(time=False, range=(0.0, 100.0))},
            axes=(uplot.Axis(label="% gait cycle"), uplot.Axis()),
            aspect=1.6,
        )  # fmt: skip
        self.gait_caption = gui.add_markdown("No whole cycle yet.")

    @property
    def window_s(self) -> float:
        return float(self.window.value)

    def show(self, series: dict[str, tuple[np.ndarray, ...]], window: float) -> None:
        for key, handle in self.plots.items():
            # float32 halves what each browser receives; a plot needs no more digits.
            handle.data = tuple(np.asarray(a, dtype=np.float32) for a in series[key])
            scales = {"x": uplot.Scale(time=False, range=(-window, 0.0))}
            if key == "d":
                d_mm, w_mm, marked = series["d"][1], series["d"][2], series["d"][4]
                half, in_range = deviation_scale(d_mm, w_mm)
                handle.data = (*handle.data[:4], np.asarray(marked * 0.85 * half, dtype=np.float32))
                scales["y"] = uplot.Scale(auto=False, range=(-half, half))
                title = deviation_title(float(np.nanmax(w_mm)) if np.isfinite(w_mm).any() else math.nan, in_range)
                if handle.title != title:
                    handle.title = title
            if handle.scales != scales:
                handle.scales = scales

    def show_gait(self, angles: tuple[np.ndarray, np.ndarray] | None, cycles: int) -> None:
        if angles is None:
            return
        self.gait.data = (self.grid, *self.normative, *angles)
        self.gait_caption.content = f"Last whole cycle shown; **{cycles}** cycles completed this session."


def metrics_markdown(cycles: list, max_rows: int = 8) -> str:
    """The metrics tab: the last cycle, the trend over the session, and the recent cycles."""
    if not cycles:
        return "No gait cycle completed yet."
    last = cycles[-1]

    def row(c):
        return (
            f"| {c.cycle} | {c.duration:.2f} | {c.rms_abs_d * 1e3:.2f} | {100 * c.fraction_in_tunnel:.0f} | "
            f"{c.robot_positive_work_total:.1f} | {c.patient_positive_work_total:.1f} | "
            f"{100 * c.assistance_ratio:.0f} |"
        )

    head = (
        "| cycle | time [s] | RMS \\|d\\| [mm] | in tunnel [%] | robot work [J] | patient work [J] | "
        "assistance ratio [%] |\n|---|---|---|---|---|---|---|"
    )
    first = cycles[0]
    trend = (
        f"**Trend** over {len(cycles)} cycles: RMS |d| {first.rms_abs_d * 1e3:.2f} → {last.rms_abs_d * 1e3:.2f} mm, "
        f"robot work {first.robot_positive_work_total:.1f} → {last.robot_positive_work_total:.1f} J, "
        f"assistance ratio {100 * first.assistance_ratio:.0f} → {100 * last.assistance_ratio:.0f} %."
    )
    return (
        f"**Last cycle** ({last.cycle}): {last.duration:.2f} s, RMS |d| {last.rms_abs_d * 1e3:.2f} mm, "
        f"{100 * last.fraction_in_tunnel:.0f} % in the tunnel, robot {last.robot_positive_work_total:.1f} J vs "
        f"patient {last.patient_positive_work_total:.1f} J, assistance ratio {100 * last.assistance_ratio:.0f} %.\n\n"
        f"{trend}\n\n{head}\n" + "\n".join(row(c) for c in cycles[-max_rows:][::-1])
    )
