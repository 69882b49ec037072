"""``exoffc report SESSION [--pdf]``: a recorded session's report for the clinician's file (``records.report``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from exoffc_core.errors import ExoffcError


def add_parser(sub) -> None:
    r = sub.add_parser("report", help="write a recorded session's report (self-contained HTML; --pdf: and a PDF)")
    r.add_argument("session", type=Path, help="a session folder, or a recording's <name>.json or <name>.rows")
    r.add_argument("--out", type=Path, default=None, help="the HTML file to write (default: beside the recording)")
    r.add_argument("--pdf", action="store_true", help="also print it to an A4 PDF (needs Chromium)")
    r.add_argument("--browser", default=None, metavar="PATH", help="the Chromium or Chrome to print with")


def run(args: argparse.Namespace) -> int:
    from exoffc_core.records.report import write_report

    try:
        report = write_report(args.session, args.out, args.pdf, args.browser)
    except (ExoffcError, OSError) as exc:
        print(f"exoffc report: error: {exc}", file=sys.stderr)
        return 2
    s = report.summary
    print(f"wrote {report.html}" + (f" and {report.pdf}" if report.pdf else ""))
    print(f"session of {s.duration_s / 60:.1f} min, {len(s.cycles)} gait cycles, {len(s.changes)} changes, "
          f"{len(s.notes)} notes and marks, {len(s.safety)} safety events")  # fmt: skip
    return 0
