"""A patient's progress across sessions as the Presets tab shows it: the last sessions of the preset's index with
the figures their reports put there (``session_summary.SessionSummary.figures``)."""

from __future__ import annotations

import math

SHOWN = 8
"""Sessions the table shows (the newest); the report's progress section has them all."""


def _num(x: object, scale: float = 1.0, digits: int = 1) -> str:
    try:
        v = float(x) * scale  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return "—"
    return f"{v:.{digits}f}" if math.isfinite(v) else "—"


def progress_markdown(preset_name: str, sessions: list[dict]) -> str:
    """Markdown: a table of the preset's last sessions, newest last, and the trend of median RMS |d| over them."""
    filed = [s for s in sessions if isinstance(s.get("figures"), dict)]
    if not filed:
        return f"**Sessions of {preset_name}**: none filed yet (a recorded session is filed when it ends)."
    lines = [f"**Sessions of {preset_name}** ({len(filed)} filed; the last {min(SHOWN, len(filed))}):", "",
             "| started (UTC) | min | cycles | median RMS \\|d\\| [mm] | field [%] | robot share [%] |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for s in filed[-SHOWN:]:
        f = s["figures"]
        started = str(s.get("started") or "")[:16].replace("T", " ")
        lines.append(f"| {started} | {_num(f.get('duration_s'), 1 / 60)} | {f.get('cycles', '—')} | "
                     f"{_num(f.get('median_rms_mm'), digits=2)} | {_num(f.get('mean_field_level'), 100, 0)} | "
                     f"{_num(f.get('robot_share'), 100, 0)} |")  # fmt: skip
    rms = [float(s["figures"]["median_rms_mm"]) for s in filed if s["figures"].get("median_rms_mm") is not None]
    if len(rms) >= 2:
        change = rms[-1] - rms[0]
        lines += ["", f"Median RMS |d| {rms[0]:.2f} → {rms[-1]:.2f} mm over {len(rms)} sessions "
                      f"({'down' if change < 0 else 'up'} {abs(change):.2f} mm)."]  # fmt: skip
    return "\n".join(lines)
