"""An HTML page printed to an A4 PDF by a headless Chromium (the report's own page, so the PDF is what a browser
prints: one source for both). Chromium is found at ``browser``, else on the PATH (chromium, chromium-browser,
google-chrome); none is a clear error naming what to install."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from exoffc_core.errors import ExoffcError

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
TIMEOUT_S = 120.0


class PdfError(ExoffcError):
    """No browser to print with, or the browser failed to print."""


def find_browser(browser: str | Path | None = None) -> Path:
    if browser is not None:
        path = Path(browser)
        if not (path.is_file() and shutil.which(str(path))):
            raise PdfError(f"--browser {str(browser)!r} is not an executable file")
        return path
    for name in CANDIDATES:
        found = shutil.which(name)
        if found:
            return Path(found)
    raise PdfError("printing a PDF needs Chromium (Debian: apt install chromium) or Chrome on the PATH, or "
                   "--browser PATH; the HTML report prints to A4 from any browser as well")  # fmt: skip


def print_pdf(html_path: Path, pdf_path: Path, browser: str | Path | None = None) -> None:
    """Print ``html_path`` to ``pdf_path`` (A4 from the page's own ``@page``; no header or footer)."""
    exe = find_browser(browser)
    with tempfile.TemporaryDirectory(prefix="exoffc-pdf-") as profile:
        cmd = [str(exe), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               f"--user-data-dir={profile}", "--no-pdf-header-footer", f"--print-to-pdf={pdf_path}",
               Path(html_path).resolve().as_uri()]  # fmt: skip
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            raise PdfError(f"{exe} did not print the PDF within {TIMEOUT_S:g} s") from None
    if proc.returncode != 0 or not pdf_path.is_file() or pdf_path.stat().st_size == 0:
        pdf_path.unlink(missing_ok=True)
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        raise PdfError(f"{exe} failed to print the PDF (exit {proc.returncode}): {' / '.join(tail)}")
