"""A study's outputs: its rows as CSV, a summary per gain set, and the spec that reproduces it.

``write_study`` writes into a new directory (refusing one that holds files, so nothing is
overwritten), each file through a temporary name and a rename, so a reader never sees half a
file: ``rows.csv`` (one row per patient and gain set, see ``sweep``), ``summary.csv`` and
``summary.txt`` (per gain set) and ``sweep.json`` (the ``SweepSpec``; ``exoffc sweep --spec`` runs
it again and gives the same rows).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from exoffc_core.errors import ExoffcError
from exoffc_core.studies.sweep import SweepSpec
from exoffc_core.user_files import UnreadableFile, parse_json, read_regular_file

MAX_SPEC_BYTES = 1 << 20
"""A ``sweep.json`` larger than this is refused unread (a spec is a few kB: the population is drawn from a seed)."""
MAX_ROWS_BYTES = 256 << 20
"""A ``rows.csv`` larger than this is refused unread (about 200 000 rows)."""

SUMMARY_COLUMNS = (
    ("gain_set", "gain set"),
    ("patients", "patients"),
    ("rms_abs_d_mm_median", "RMS|d| median [mm]"),
    ("rms_abs_d_mm_p90", "RMS|d| p90 [mm]"),
    ("settled_pct", "settled [%]"),
    ("settle_time_s_median", "settle median [s]"),
    ("in_tunnel_pct_mean", "in tunnel [%]"),
    ("assistance_ratio_median", "assistance median"),
    ("robot_work_J_median", "robot work median [J]"),
    ("field_level_pct_median", "field level median [%]"),
    ("peak_tau_hip_Nm_p95", "hip τ p95 [N·m]"),
    ("peak_tau_knee_Nm_p95", "knee τ p95 [N·m]"),
    ("limit_hit", "limit hit"),
    ("limited_pct_p95", "limited p95 [%]"),
    ("latched", "latched"),
)


class StudyWriteError(ExoffcError):
    """The study's output could not be written; nothing existing was overwritten."""


def _stat(values: Sequence[float], fn) -> float:
    x = np.asarray([v for v in values if isinstance(v, (int, float)) and math.isfinite(v)], dtype=float)
    return float(fn(x)) if x.size else math.nan


def summarize(spec: SweepSpec, rows: Sequence[dict]) -> list[dict[str, object]]:
    """Per gain set (in the spec's order): medians, tails and counts over its patients."""
    out = []
    for g in spec.gain_sets:
        mine = [r for r in rows if r["gain_set"] == g.label]
        names = ("rms_abs_d_mm", "settle_time_s", "in_tunnel_pct", "assistance_ratio", "peak_tau_hip_Nm",
                 "peak_tau_knee_Nm", "limited_pct", "robot_work_J", "field_level_pct")  # fmt: skip
        col = {k: [r.get(k, math.nan) for r in mine] for k in names}  # a study written before a column: NaN
        settled = [v for v in col["settle_time_s"] if math.isfinite(v)]
        out.append({
            "gain_set": g.label,
            "patients": len(mine),
            "rms_abs_d_mm_median": _stat(col["rms_abs_d_mm"], np.median),
            "rms_abs_d_mm_p90": _stat(col["rms_abs_d_mm"], lambda x: np.percentile(x, 90)),
            "settled_pct": 100.0 * len(settled) / len(mine) if mine else math.nan,
            "settle_time_s_median": _stat(settled, np.median),
            "in_tunnel_pct_mean": _stat(col["in_tunnel_pct"], np.mean),
            "assistance_ratio_median": _stat(col["assistance_ratio"], np.median),
            "robot_work_J_median": _stat(col["robot_work_J"], np.median),
            "field_level_pct_median": _stat(col["field_level_pct"], np.median),
            "peak_tau_hip_Nm_p95": _stat(col["peak_tau_hip_Nm"], lambda x: np.percentile(x, 95)),
            "peak_tau_knee_Nm_p95": _stat(col["peak_tau_knee_Nm"], lambda x: np.percentile(x, 95)),
            "limit_hit": sum(bool(r["limit_hit"]) for r in mine),
            "limited_pct_p95": _stat(col["limited_pct"], lambda x: np.percentile(x, 95)),
            "latched": sum(r["latched"] != "NONE" for r in mine),
        })  # fmt: skip
    return out


def _fmt(v: object) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def summary_table(summary: Sequence[dict]) -> str:
    """The summary as an aligned text table (what ``exoffc sweep`` prints)."""
    head = [label for _, label in SUMMARY_COLUMNS]
    body = [[_fmt(s[key]) for key, _ in SUMMARY_COLUMNS] for s in summary]
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) if i == 0 else h.rjust(w) for i, (h, w) in enumerate(zip(head, widths)))]
    lines += ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in body]
    return "\n".join(lines)


def _csv(rows: Sequence[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else [], lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def check_new_directory(out_dir: str | Path) -> Path:
    """``out_dir`` as a Path if a study may be written there (absent or empty), else ``StudyWriteError``."""
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise StudyWriteError(f"{out} already exists and is not an empty directory; choose another --out")
    return out


def write_study(out_dir: str | Path, spec: SweepSpec, rows: Sequence[dict], summary: Sequence[dict]) -> Path:
    """Write the study into ``out_dir`` (created; refused if it already holds files). Returns the directory."""
    out = check_new_directory(out_dir)
    files = {
        "rows.csv": _csv(rows),
        "summary.csv": _csv(summary),
        "summary.txt": summary_table(summary) + "\n",
        "sweep.json": json.dumps(spec.model_dump(mode="json"), indent=1) + "\n",
    }
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            tmp = out / f".{name}.tmp"
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, out / name)
    except OSError as exc:
        raise StudyWriteError(f"cannot write the study into {out}: {exc}") from None
    return out


def read_rows(path: str | Path) -> list[dict[str, str]]:
    """The rows of a ``rows.csv`` as strings (as written); ``ValueError`` naming the file and the line for one
    that is not a regular file, larger than ``MAX_ROWS_BYTES``, not UTF-8, or not well-formed CSV (a field
    over csv's 128 KiB limit among them)."""
    text = read_regular_file(path, MAX_ROWS_BYTES).decode("utf-8")
    reader = csv.DictReader(io.StringIO(text, newline=""))
    try:
        return list(reader)
    except csv.Error as exc:
        raise UnreadableFile(f"{path}: after line {reader.line_num}: {exc}") from None


def read_spec(path: str | Path) -> SweepSpec:
    """The ``SweepSpec`` of a ``sweep.json``; ``ValueError`` (a pydantic ``ValidationError`` among them) for one
    that is not a regular file, larger than ``MAX_SPEC_BYTES``, nested too deep, naming a key twice or invalid."""
    data = read_regular_file(path, MAX_SPEC_BYTES)
    parse_json(data, str(path))  # nesting and duplicate keys, before pydantic reads it
    return SweepSpec.model_validate_json(data)
