"""The Progression tab's text: where progressive assistance and catch cycles are and why the level last changed.

Pure functions of the loop status (and the session's cycles, for the comparison a catch cycle is for), in the
dashboard's units (%, mm).
"""

from __future__ import annotations

import math

from exoffc_core.runtime.status import LoopStatus

PHASE_TEXT = {"ordinary": "waiting", "ramping_down": "ramping down to the catch level",
              "catch": "**catch cycle now**", "restoring": "ramping back up"}  # fmt: skip


def _mm(x: object) -> str:
    return f"{1e3 * x:.1f}" if isinstance(x, float) and math.isfinite(x) else "—"


def progression_markdown(status: LoopStatus) -> str:
    """Progressive assistance: off, or its level, counts and last steps with their reasons."""
    p = status.progression
    s = status.progression_settings
    targets = (f"targets RMS |d| ≤ {1e3 * s.rms_target:g} mm, peak ≤ {1e3 * s.peak_target:g} mm · "
               f"N {s.cycles_on_target}, M {s.cycles_off_target} · step {100 * s.step:g} points · "
               f"floor {100 * s.floor:g} %, ceiling {100 * s.ceiling:g} %")  # fmt: skip
    if p is None:
        return f"**Progressive assistance: off.** On, it would use: {targets}."
    state = "**paused**" if p.paused else "**on**"
    lines = [
        f"Progressive assistance {state}: field level **{100 * p.level:.0f} %** · on target {p.on_count}/"
        f"{s.cycles_on_target} · off target {p.off_count}/{s.cycles_off_target}",
        f"{targets}.",
    ]
    if p.steps:
        lines.append("| cycle | level [%] | why |\n|---|---|---|")
        lines += [f"| {e['cycle']} | {100 * e['previous']:.0f} → {100 * e['level']:.0f} | {e['reason']} |"
                  for e in reversed(p.steps[-6:])]  # fmt: skip
    else:
        lines.append("No step yet.")
    return "\n\n".join(lines[:2]) + "\n\n" + "\n".join(lines[2:])


def catch_markdown(status: LoopStatus, cycles: list) -> str:
    """Catch cycles: off, or the next one and the last ones beside the ordinary cycles' median RMS |d|."""
    c = status.catch
    s = status.catch_settings
    plan = f"one cycle in {s.every} at {100 * s.level:g} % field, aborted past |d| {1e3 * s.abort_d:g} mm"
    if c is None:
        return f"**Catch cycles: off.** On: {plan}."
    when = PHASE_TEXT.get(c.phase, c.phase) if c.phase != "ordinary" else f"next in {c.cycles_to_next} cycles"
    ordinary = sorted(m.rms_abs_d for m in cycles[-50:] if not m.catch and math.isfinite(m.rms_abs_d))
    median = ordinary[len(ordinary) // 2] if ordinary else math.nan
    head = f"Catch cycles **on**: {plan} · {when} · ordinary cycles' median RMS |d| {_mm(median)} mm."
    if not c.results:
        return head + "\n\nNo catch cycle yet."
    rows = [f"| {r['cycle'] if r['cycle'] is not None else '—'} | {_mm(r['rms_abs_d'])} | {_mm(r['peak_abs_d'])} | "
            f"{'aborted' if r['aborted'] else 'done'} |" for r in reversed(c.results[-6:])]  # fmt: skip
    return head + "\n\n| catch cycle | RMS \\|d\\| [mm] | peak \\|d\\| [mm] | |\n|---|---|---|---|\n" + "\n".join(rows)
