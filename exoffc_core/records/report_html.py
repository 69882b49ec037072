"""The session report as one self-contained HTML page: inline CSS and SVG, nothing to fetch, A4 when printed.

Four printed pages: the session (facts, settings at the start, every change of gains and levels), the per-cycle
trends, the gait of the first and the last minute, then faults and stops, notes and marks and the patient's
progress across sessions. Every text from a recording is HTML-escaped.
"""

from __future__ import annotations

import datetime as dt
import html
import math
from collections.abc import Sequence

import numpy as np

from exoffc_core.records.report_figures import gait_svg, progress_svg, trends_svg
from exoffc_core.records.session_summary import GAIN_NAMES, Entry, SessionSummary, gain_text

MAX_LIST_ROWS = 40
"""Rows a list shows on the first page before it says how many more there are (the page must stay one page)."""

CSS = """
@page { size: A4; margin: 12mm 12mm 14mm 12mm; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", "Helvetica", "Arial", sans-serif; font-size: 9pt; color: #111; margin: 0 auto;
       max-width: 186mm; line-height: 1.3; }
h1 { font-size: 15pt; margin: 0 0 2mm 0; }
h2 { font-size: 11pt; margin: 4mm 0 1.5mm 0; border-bottom: 1px solid #1f5fa8; color: #1f5fa8; }
section.page { break-before: page; }
table { border-collapse: collapse; width: 100%; margin-bottom: 2mm; }
th, td { text-align: left; vertical-align: top; padding: 0.6mm 1.5mm; border-bottom: 1px solid #ddd; }
th { background: #eef2f8; font-weight: bold; }
table.facts td:first-child { width: 38%; color: #444; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.refused { color: #b00020; }
.note { color: #444; font-size: 8pt; }
svg { width: 100%; height: auto; display: block; }
@media screen { body { padding: 8mm; }
                section.page { border-top: 2px dashed #bbb; margin-top: 8mm; padding-top: 4mm; } }
"""


def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "—"
    m, s = divmod(max(0.0, seconds), 60.0)
    h, m = divmod(int(m), 60)
    return f"{h}:{m:02d}:{s:04.1f}" if h else f"{m:d}:{s:04.1f}"


def _fmt(x: float, digits: int = 1, unit: str = "") -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return f"{x:.{digits}f}{(' ' + unit) if unit else ''}"


def _when(started: str | None) -> str:
    if not started:
        return "—"
    try:
        return dt.datetime.fromisoformat(started).astimezone(dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    except ValueError:
        return started


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], cls: str = "") -> str:
    head = "".join(f"<th>{h}</th>" for h in header)
    body = "".join("<tr>" + "".join(r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _entries(entries: Sequence[Entry], empty: str, limit: int = MAX_LIST_ROWS) -> str:
    if not entries:
        return f'<p class="note">{_e(empty)}</p>'
    rows = []
    for en in entries[:limit]:
        what = _e(en.what) + (f' <span class="refused">(refused: {_e(en.refused)})</span>' if en.refused else "")
        rows.append([f'<td class="num">{_clock(en.t)}</td>', f"<td>{_e(en.who)}</td>", f"<td>{what}</td>"])
    more = f'<p class="note">… and {len(entries) - limit} more (the event log has them all).</p>' \
        if len(entries) > limit else ""  # fmt: skip
    return _table(["time", "who", "what"], rows) + more


def _facts(s: SessionSummary) -> str:
    code = s.code_version or {}
    commit = code.get("commit")
    facts = [
        ("Patient (pseudonymous id)", s.patient_id or "—"), ("Preset", s.preset_name or "—"),
        ("Session started", _when(s.started_wall)), ("Duration", _clock(s.duration_s)),
        ("Gait cycles completed", str(len(s.cycles))), ("Steps", str(2 * len(s.cycles))),
        ("Cadence (median)", _fmt(s.cadence, 1, "steps/min")),
        ("Median RMS |d| per cycle", _fmt(s.median_rms_mm, 2, "mm")),
        ("Robot's share of the positive work", _fmt(100 * s.robot_share, 0, "%")),
        ("Leg", "simulated" if s.plant == "simulated" else (s.plant or "—")), ("Control mode", s.mode or "—"),
        ("Normative reference", f"Schwartz et al. 2008, {s.speed_group} speed"),
        ("Recording", f"{s.rows} rows at {s.rate_hz:g} Hz, {s.dropped_rows} dropped"
                      + ("" if s.finished else "; cut short (no final sidecar)")
                      + (f"; {s.stop_reason}" if s.stop_reason else "")),
        ("Code", f"exoffc {code.get('package') or '?'}" + (f", commit {commit[:12]}" if commit else "")),
    ]  # fmt: skip
    rows = "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in facts)
    return f'<table class="facts"><tbody>{rows}</tbody></table>'


def _settings(s: SessionSummary) -> str:
    g = s.gains_at_start
    cells = [f"<td>{_e(gain_text(name, g.get(name)))}</td>" for name in GAIN_NAMES if name in g]
    level = f"<td>field level {_fmt(100 * s.assistance_at_start, 0, '%')}</td>"
    rows = [cells[i : i + 4] for i in range(0, len(cells), 4)] + [[level]]
    return _table(["gains and levels at the start", "", "", ""], rows)


def _cycle_table(s: SessionSummary) -> str:
    if not s.cycles:
        return '<p class="note">No gait cycle was completed.</p>'
    k = min(5, len(s.cycles))
    parts = (("first", s.cycles[:k]), ("last", s.cycles[-k:]))

    def med(cs, f) -> float:
        return float(np.median([f(c) for c in cs]))

    columns = ((lambda c: 1e3 * c.rms_abs_d, 2), (lambda c: 1e3 * c.peak_abs_d, 2),
               (lambda c: 100 * c.fraction_in_tunnel, 1), (lambda c: c.robot_positive_work_total, 2),
               (lambda c: c.patient_positive_work_total, 2), (lambda c: 100 * c.field_level, 0),
               (lambda c: 100 * c.compensation_level, 0))  # fmt: skip
    rows = [[f"<td>{name} {k} cycles</td>", *(f'<td class="num">{_fmt(med(cs, f), d)}</td>' for f, d in columns)]
            for name, cs in parts]  # fmt: skip
    return _table(["median of", "RMS |d| [mm]", "peak |d| [mm]", "in tunnel [%]", "robot+ [J]", "patient+ [J]",
                   "field [%]", "comp. [%]"], rows)  # fmt: skip


def _progress(s: SessionSummary, earlier: Sequence[dict]) -> str:
    sessions = [*earlier, {**s.figures(), "started": s.started_wall, "this": True}]
    rows = []
    for i, e in enumerate(sessions, 1):
        this = " (this one)" if e.get("this") else ""
        rows.append([f'<td class="num">{i}</td>', f"<td>{_e(_when(e.get('started')))}{this}</td>",
                     f'<td class="num">{_clock(float(e.get("duration_s") or math.nan))}</td>',
                     f'<td class="num">{_e(e.get("cycles", "—"))}</td>',
                     f'<td class="num">{_fmt(_num(e.get("median_rms_mm")), 2)}</td>',
                     f'<td class="num">{_fmt(100 * _num(e.get("mean_field_level")), 0)}</td>',
                     f'<td class="num">{_fmt(100 * _num(e.get("mean_compensation_level")), 0)}</td>',
                     f'<td class="num">{_fmt(100 * _num(e.get("robot_share")), 0)}</td>'])  # fmt: skip
    table = _table(["#", "started", "duration", "cycles", "median RMS |d| [mm]", "field [%]", "comp. [%]",
                    "robot share [%]"], rows[-12:])  # fmt: skip
    figure = progress_svg(sessions) if len(sessions) >= 2 else '<p class="note">The first recorded session.</p>'
    return table + figure


def _num(x: object) -> float:
    try:
        return float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def report_html(s: SessionSummary, earlier: Sequence[dict] = (), rms_target_mm: float | None = None) -> str:
    """The whole page. ``earlier``: the patient's earlier sessions' figures (``SessionSummary.figures``, with
    ``started``), oldest first."""
    title = f"exoffc session report — {s.patient_id or 'unknown patient'} — {_when(s.started_wall)}"
    body = f"""
<h1>Session report</h1>
<p class="note">Patient {_e(s.patient_id or "—")} · preset {_e(s.preset_name or "—")} · {_e(_when(s.started_wall))}</p>
<h2>Session</h2>
{_facts(s)}
{_settings(s)}
<h2>Changes of gains and levels</h2>
{_entries(s.changes, "No change: the session ran at the settings it started with.")}
<section class="page">
<h2>Per-cycle trends</h2>
{trends_svg(s.cycles, s.t0, s.notes, rms_target_mm) if s.cycles else ""}
{_cycle_table(s)}
<p class="note">Each cycle at its middle; RMS and peak |d| are the foot's distance to the desired path; the robot's
and the patient's positive work sum over both joints; the robot's share is robot / (robot + patient).</p>
</section>
<section class="page">
<h2>Gait: hip and knee flexion against % gait cycle</h2>
{gait_svg(s.first_minute, s.last_minute, s.speed_group)}
<p class="note">The leg's angles averaged over each minute's cycles, in 2 % bins. Hip flexion is the thigh's angle
plus the normative mean pelvic tilt (the pelvis is not measured). The dashed reference is the path the field
tracked, by inverse kinematics: its knee floor is the regularized path's, not a deficit of the patient.</p>
</section>
<section class="page">
<h2>Faults and stops</h2>
{_entries(s.safety, "No fault, STOP, arm or disarm in this session.")}
<h2>Notes and marks</h2>
{_entries(s.notes, "No note or mark was taken.")}
<h2>Progress across sessions</h2>
{_progress(s, earlier)}
</section>
"""
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{_e(title)}</title>'
            f"<style>{CSS}</style></head><body>{body}</body></html>\n")  # fmt: skip
