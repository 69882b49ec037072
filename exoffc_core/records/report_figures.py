"""The report's figures as inline SVG (matplotlib, text drawn as paths: nothing to fetch, prints sharp).

matplotlib's object API only (``Figure``, no pyplot): no global state, no display needed, safe on any thread.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from exoffc_core.records.gait_curves import GaitCurves, normative_band
from exoffc_core.records.session_summary import Entry
from exoffc_core.runtime.metrics import CycleMetrics

WIDTH_IN = 7.2
"""Figure width [in]: the A4 page's text width (186 mm)."""
BLUE, ORANGE, GREEN, GREY, RED = "#1f5fa8", "#d0701c", "#2a8a3e", "#9a9a9a", "#b00020"


def _svg(fig: Figure) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight", metadata={"Date": None, "Creator": None})
    text = buf.getvalue()
    return text[text.index("<svg") :]  # the XML prolog and DOCTYPE have no place inside HTML


def _marks(ax, notes: Sequence[Entry], label: bool) -> None:
    for n in notes:
        ax.axvline(n.t / 60.0, color=GREY, lw=0.8, ls=":")
        if label:
            ax.annotate(n.what[:24], (n.t / 60.0, 1.0), xycoords=("data", "axes fraction"), rotation=90,
                        fontsize=6, va="top", ha="right", color="#555555")  # fmt: skip


def trends_svg(cycles: Sequence[CycleMetrics], t0: float, notes: Sequence[Entry], rms_target_mm: float | None) -> str:
    """Per-cycle trends against the session time [min] (each cycle at its middle); notes and marks as dotted lines."""
    fig = Figure(figsize=(WIDTH_IN, 7.4))
    axes = fig.subplots(4, 1, sharex=True)
    x = np.array([(c.t_start - t0 + c.duration / 2) / 60.0 for c in cycles])
    rms = np.array([c.rms_abs_d for c in cycles]) * 1e3
    peak = np.array([c.peak_abs_d for c in cycles]) * 1e3
    a = axes[0]
    a.plot(x, rms, color=BLUE, lw=1.2, label="RMS |d|")
    a.plot(x, peak, color=ORANGE, lw=0.9, label="peak |d|")
    if rms_target_mm is not None and math.isfinite(rms_target_mm):
        a.axhline(rms_target_mm, color=GREEN, lw=0.8, ls="--", label="RMS target")
    a.set_ylabel("deviation [mm]")
    a.legend(fontsize=7, loc="upper right", ncols=3)
    a = axes[1]
    a.plot(x, [100 * c.fraction_in_tunnel for c in cycles], color=BLUE, lw=1.2)
    a.set_ylabel("in tunnel [%]")
    a.set_ylim(0, 105)
    a = axes[2]
    a.plot(x, [c.robot_positive_work_total for c in cycles], color=ORANGE, lw=1.2, label="robot")
    a.plot(x, [c.patient_positive_work_total for c in cycles], color=BLUE, lw=1.2, label="patient")
    a.set_ylabel("positive work\nper cycle [J]")
    a.legend(fontsize=7, loc="upper right", ncols=2)
    a = axes[3]
    a.plot(x, [100 * c.field_level for c in cycles], color=BLUE, lw=1.2, label="field level")
    a.plot(x, [100 * c.compensation_level for c in cycles], color=GREEN, lw=1.0, label="compensation level")
    a.plot(x, [100 * c.assistance_ratio for c in cycles], color=ORANGE, lw=1.0, ls="--",
           label="robot share of the work")  # fmt: skip
    a.set_ylabel("[%]")
    a.set_ylim(-3, 105)
    a.legend(fontsize=7, loc="lower left", ncols=3)
    a.set_xlabel("session time [min]  (dotted: notes and marks)")
    for i, ax in enumerate(axes):
        _marks(ax, notes, label=i == 0)
        ax.grid(alpha=0.3, lw=0.5)
        ax.tick_params(labelsize=7)
    fig.align_ylabels(axes)
    return _svg(fig)


def gait_svg(first: GaitCurves | None, last: GaitCurves | None, speed_group: str) -> str:
    """Hip and knee flexion against % gait cycle, the first and the last minute side by side, over the normative
    mean ± 1 SD and beside the reference the field tracked (its knee floor included)."""
    band = normative_band(speed_group)
    fig = Figure(figsize=(WIDTH_IN, 5.6))
    axes = fig.subplots(2, 2, sharex=True, sharey="row")
    for col, (title, curves) in enumerate((("first minute", first), ("last minute", last))):
        for row, joint in enumerate(("hip", "knee")):
            ax = axes[row][col]
            mean, sd = band[joint], band[f"{joint}_sd"]
            ax.fill_between(band["pct"], mean - sd, mean + sd, color=GREY, alpha=0.35, lw=0,
                            label=f"normative ± 1 SD ({speed_group})")  # fmt: skip
            ax.plot(band["pct"], mean, color=GREY, lw=0.8)
            if curves is not None:
                ax.plot(curves.pct, getattr(curves, f"{joint}_reference"), color=GREEN, lw=1.1, ls="--",
                        label="reference tracked")  # fmt: skip
                ax.plot(curves.pct, getattr(curves, joint), color=BLUE, lw=1.4, label="this leg")
                heading = f"{title} ({curves.cycles:.0f} cycles)"
            else:
                heading = f"{title} (no whole cycle)"
            if row == 0:
                ax.set_title(heading, fontsize=9)
            if col == 0:
                ax.set_ylabel(f"{joint} flexion [deg]")
            if row == 1:
                ax.set_xlabel("% gait cycle")
            ax.grid(alpha=0.3, lw=0.5)
            ax.tick_params(labelsize=7)
            ax.set_xlim(0, 100)
    axes[0][0].legend(fontsize=7, loc="upper right")
    return _svg(fig)


def progress_svg(sessions: Sequence[dict]) -> str:
    """The patient's sessions in order: median RMS |d| [mm], mean field level and robot share [%]."""
    fig = Figure(figsize=(WIDTH_IN, 2.6))
    ax1, ax2 = fig.subplots(1, 2)
    k = np.arange(1, len(sessions) + 1)

    def series(key: str, scale: float = 1.0) -> np.ndarray:
        return np.array([np.nan if s.get(key) is None else float(s[key]) * scale for s in sessions])

    ax1.plot(k, series("median_rms_mm"), "o-", color=BLUE, ms=3, lw=1.2)
    ax1.set_ylabel("median RMS |d| [mm]")
    ax2.plot(k, series("mean_field_level", 100), "o-", color=BLUE, ms=3, lw=1.2, label="field level")
    ax2.plot(k, series("robot_share", 100), "o--", color=ORANGE, ms=3, lw=1.0, label="robot share")
    ax2.set_ylabel("[%]")
    ax2.set_ylim(-3, 105)
    ax2.legend(fontsize=7)
    for ax in (ax1, ax2):
        ax.set_xlabel("session")
        ax.set_xticks(k)
        ax.grid(alpha=0.3, lw=0.5)
        ax.tick_params(labelsize=7)
    return _svg(fig)
