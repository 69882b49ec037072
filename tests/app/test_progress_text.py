"""The Presets tab's progress table: the preset's filed sessions, newest last, and the trend of median RMS |d|."""

from __future__ import annotations

from exoffc_app.views.progress_text import SHOWN, progress_markdown


def filed(day: int, rms: float | None, field: float = 0.8) -> dict:
    return {"started": f"2026-12-{day:02d}T09:00:00+00:00", "recorded": True,
            "figures": {"duration_s": 1200.0, "cycles": 400, "median_rms_mm": rms, "mean_field_level": field,
                        "robot_share": 0.75}}  # fmt: skip


def test_no_filed_session_says_so() -> None:
    text = progress_markdown("p-007", [{"started": "2026-12-01T09:00:00+00:00", "recorded": False}])
    assert text == "**Sessions of p-007**: none filed yet (a recorded session is filed when it ends)."


def test_the_last_sessions_and_the_rms_trend() -> None:
    sessions = [filed(d, 3.0 - 0.2 * d) for d in range(1, 12)] + [{"started": "2026-12-20", "recorded": False}]
    text = progress_markdown("p-007", sessions)
    rows = [line for line in text.splitlines() if line.startswith("| 2026")]
    assert len(rows) == SHOWN and rows[-1] == "| 2026-12-11 09:00 | 20.0 | 400 | 0.80 | 80 | 75 |"
    assert "11 filed; the last 8" in text
    assert text.endswith("Median RMS |d| 2.80 → 0.80 mm over 11 sessions (down 2.00 mm).")


def test_missing_figures_show_a_dash() -> None:
    text = progress_markdown("p-007", [filed(1, None, field=float("nan"))])
    assert "| 2026-12-01 09:00 | 20.0 | 400 | — | — | 75 |" in text and "Median RMS" not in text
