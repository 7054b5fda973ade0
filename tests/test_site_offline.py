"""The built documentation site opened from disk (``site/index.html`` as a ``file://`` URL, no
server), as the README tells a reader to: its pages load and its search finds the page of each
query of ``dev/site_check.py``, which needs the offline plugin of ``mkdocs.yml``.

Needs ``make docs`` first (``make test`` builds the site before pytest), Debian's ``chromium``
and Playwright (the ``test`` extra); skips without them."""

from __future__ import annotations

import importlib.util
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SITE = ROOT / "site"
CHROMIUM = pathlib.Path("/usr/bin/chromium")
SCRIPT = ROOT / "dev" / "site_check.py"


def searches() -> dict[str, str]:
    """``site_check.SEARCHES``: query -> the page it must find."""
    spec = importlib.util.spec_from_file_location("site_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.SEARCHES


pytestmark = pytest.mark.integration


def test_search_works_on_the_site_opened_from_disk(tmp_path):
    if not CHROMIUM.is_file():
        pytest.skip(f"no {CHROMIUM}: install Debian's chromium (apt-get install chromium) for this check")
    if importlib.util.find_spec("playwright") is None:
        pytest.skip("no Playwright: pip install -e '.[test]' (never `playwright install`: it uses Debian's chromium)")
    if not (SITE / "index.html").is_file():
        pytest.skip(f"no {SITE / 'index.html'}: run make docs first")
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), str(SITE), str(tmp_path), "--file"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    report = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"site check failed (a site/ older than mkdocs.yml? run make docs):\n{report}"
    assert f"site at {SITE.as_uri()}/" in report
    for query, page in searches().items():
        assert f"search {query!r}: " in report and f"{page} found" in report, report
