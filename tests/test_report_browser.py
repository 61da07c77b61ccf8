"""The report in a real headless browser (Debian's chromium): it loads with no page or console
errors, every figure is drawn with a non-zero size, and a screenshot is kept as an artifact
(``test-artifacts/report.png``, or ``$COFORCE_TEST_ARTIFACTS``)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

CHROMIUM = (
    shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
)
pytestmark = pytest.mark.skipif(
    CHROMIUM is None,
    reason="no chromium on this machine (Debian: apt-get install chromium); CI installs it",
)


def _chromium(*args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    base = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--no-first-run",
        "--virtual-time-budget=5000",
        "--window-size=1200,2400",
    ]
    return subprocess.run(base + list(args), capture_output=True, text=True, timeout=timeout)


def test_report_opens_in_a_browser(new_user):
    """The new user's ``coforce-out/report.html`` (the README's first command, every paper scenario)."""
    report = new_user.out / "report.html"
    url = report.resolve().as_uri()
    dom = _chromium("--dump-dom", url).stdout
    m_fig = re.search(r'data-figures="(\d+)/(\d+)"', dom)
    m_err = re.search(r'data-errors="(\d+)"', dom)
    assert m_fig and m_err, dom[:500]
    drawn, total = int(m_fig.group(1)), int(m_fig.group(2))
    assert total >= 20 and drawn == total  # every figure has a non-zero size
    assert int(m_err.group(1)) == 0  # no page errors, no console errors
    art = Path(
        os.environ.get(
            "COFORCE_TEST_ARTIFACTS", Path(__file__).resolve().parents[1] / "test-artifacts"
        )
    )
    art.mkdir(parents=True, exist_ok=True)
    shot = art / "report.png"
    r = _chromium(f"--screenshot={shot}", url)
    assert shot.exists() and shot.stat().st_size > 10_000, r.stderr[-1000:]
