"""`bench --web` whose browser cannot start (a memory limit, a missing library, a crash) says so in one line."""

import os
import stat

import pytest

from moldosc.errors import MoldoscError


def test_a_browser_that_fails_to_start_ends_the_bench_in_one_line(tmp_path, monkeypatch):
    # A stand-in for Chromium under a memory limit: it dies at once, as the real one does when it cannot map its
    # heap (before, Playwright's traceback ended the command).
    broken = tmp_path / "chromium"
    broken.write_text("#!/bin/sh\necho 'FATAL: Oilpan: CagedHeap reservation failed: Out of memory' >&2\nexit 1\n")
    broken.chmod(broken.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("MOLDOSC_CHROMIUM", str(broken))
    pytest.importorskip("playwright")
    from moldosc.benchmarks.web import run_web_bench

    with pytest.raises(MoldoscError) as err:
        run_web_bench(1.0, interval_s=0.5)
    text = str(err.value)
    assert text.startswith(f"bench --web: the browser {broken} failed: ") and "\n" not in text
    assert "Traceback" not in text and os.path.exists(broken)
