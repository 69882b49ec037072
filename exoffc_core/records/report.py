"""``exoffc report SESSION``: a recorded session's report, as self-contained HTML and (``--pdf``) a PDF of it.

SESSION is a session folder (the dashboard's) or any of a recording's files. The report goes beside the
recording as ``<name>-report.html`` (and ``.pdf``) unless ``out`` names another file; each is written to a
temporary file and linked into place, never over an existing file. The patient's earlier sessions come from the
preset's session index (``session_folders``: the folder's parent holds it); a recording outside one has none.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import os
import tempfile
from pathlib import Path

from exoffc_core.errors import ExoffcError
from exoffc_core.records.pdf_print import print_pdf
from exoffc_core.records.report_html import report_html
from exoffc_core.records.session_folders import INDEX, read_index_file
from exoffc_core.records.session_summary import SessionSummary, summarize
from exoffc_core.runtime.recording_file import RecordingError, RecordingPaths, find_recording, load_recording


class ReportError(ExoffcError):
    """A report cannot be made (no recording, an existing output file)."""


@dataclasses.dataclass(frozen=True)
class Report:
    html: Path
    pdf: Path | None
    summary: SessionSummary


def session_report(target: str | Path) -> tuple[str, SessionSummary]:
    """The report page of the recording ``target`` names, and what it says."""
    page, summary, _ = _report_of(target)
    return page, summary


def _report_of(target: str | Path) -> tuple[str, SessionSummary, RecordingPaths]:
    try:
        paths = find_recording(target)
        recording = load_recording(paths.sidecar)
    except RecordingError as exc:
        raise ReportError(str(exc)) from None
    summary = summarize(recording)
    target_m = (recording.settings.get("progression_settings") or {}).get("rms_target")
    earlier = earlier_sessions(paths.sidecar.parent, summary.started_wall)
    page = report_html(summary, earlier, None if target_m is None else 1e3 * float(target_m))
    return page, summary, paths


def earlier_sessions(folder: Path, started: str | None) -> list[dict]:
    """The figures of the sessions in the index beside ``folder`` that started before ``started``, oldest first."""
    index = folder.parent / INDEX
    if not index.is_file() or started is None:
        return []
    try:
        this = dt.datetime.fromisoformat(started)
    except ValueError:
        return []
    out = []
    for e in read_index_file(index):
        figures = e.get("figures")
        try:
            when = dt.datetime.fromisoformat(str(e.get("started")))
        except ValueError:
            continue
        if isinstance(figures, dict) and e.get("folder") != folder.name and when < this:
            out.append({**figures, "started": e.get("started")})
    return sorted(out, key=lambda f: str(f["started"]))


def write_report(target: str | Path, out: Path | None = None, pdf: bool = False,
                 browser: str | Path | None = None) -> Report:  # fmt: skip
    """Write the report (and its PDF) and return where; refuses to overwrite."""
    page, summary, paths = _report_of(target)
    html_path = Path(out) if out is not None else paths.sidecar.with_name(f"{paths.name}-report.html")
    pdf_path = html_path.with_suffix(".pdf") if pdf else None
    for p in (html_path, pdf_path):
        if p is not None and p.exists():
            raise ReportError(f"{str(p)!r} exists; a report never overwrites: give another --out")
    _atomic(html_path, page.encode("utf-8"))
    if pdf_path is not None:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{pdf_path.name}.", suffix=".tmp.pdf", dir=pdf_path.parent)
        os.close(fd)
        tmp = Path(tmp_name)
        try:
            tmp.unlink()
            print_pdf(html_path, tmp, browser)
            os.link(tmp, pdf_path)
        finally:
            tmp.unlink(missing_ok=True)
    return Report(html_path, pdf_path, summary)


def _atomic(out: Path, data: bytes) -> None:
    fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    tmp = Path(name)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.link(tmp, out)  # fails if it appeared meanwhile: never overwrites
    finally:
        tmp.unlink(missing_ok=True)
