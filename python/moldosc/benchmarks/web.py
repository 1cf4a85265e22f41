"""`moldosc bench --web SECONDS`: the live view in a browser, measured by the browser.

The testbed is served at 1 kHz under its IMC controller with the web view on loopback; headless
Chromium (Playwright; ``$MOLDOSC_CHROMIUM`` or the system's ``chromium``) logs in as an operator and
shows a 10 s window (10 000 samples per trace). Every ``interval`` seconds the page's own counters
are read through the Performance API: frames received per second, the paint intervals of
requestAnimationFrame (a paint later than 1.5 × the display's median interval is a dropped frame), the
time a frame takes to draw, long tasks (> 50 ms, PerformanceObserver), and the JavaScript heap
(``performance.memory.usedJSHeapSize`` after a collection where the browser allows one). Beside them,
the loop's late steps and lateness, before the page (the baseline) and with it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from moldosc.config import load_preset
from moldosc.errors import ConfigError, MoldoscError

__all__ = ["WebSample", "run_web_bench", "web_table"]

WINDOW_S = 10.0
PASSWORD = "benchmark password"


@dataclasses.dataclass(frozen=True)
class WebSample:
    """One interval of the page's measurements (``at_s``: its end, from the page's first frame)."""

    at_s: float
    frames_per_s: float
    paint_median_ms: float
    dropped_frames: int
    paints: int
    render_median_ms: float
    render_p99_ms: float
    long_tasks: int
    heap_mb: float | None
    late_steps: int
    steps: int
    lateness_p999_us: float


_READ = """() => {
  const s = window.moldoscView;
  const gaps = [];
  for (let i = 1; i < s.paints.length; i++) gaps.push(s.paints[i] - s.paints[i - 1]);
  const out = {frames: s.frames, gaps, render: s.renderMs.slice(), longTasks: s.longTasks,
               heap: performance.memory ? performance.memory.usedJSHeapSize : null};
  s.paints.length = 0; s.renderMs.length = 0;
  return out;
}"""


#: How long the page may take to draw its first frames [s].
FIRST_FRAMES_S = 60.0


@contextlib.contextmanager
def _browser_failures(chromium: str) -> Iterator[None]:
    """A browser that cannot start or dies (out of memory under a limit, a crashed renderer, a page that never
    draws) ends the bench in one line naming the browser and its first words, never Playwright's traceback."""
    from playwright.sync_api import Error as PlaywrightError

    try:
        yield
    except PlaywrightError as exc:
        first = next((line.strip() for line in str(exc).splitlines() if line.strip()), type(exc).__name__)
        raise MoldoscError(f"bench --web: the browser {chromium} failed: {first[:300]} (memory short? "
                           "`free -m`; a crashed renderer or a page that never drew shows the same)") from None


def run_web_bench(seconds: float, interval_s: float = 60.0, realtime: bool = False,
                  progress=None) -> tuple[list[WebSample], dict]:
    """Serve (with ``realtime``: the loop under SCHED_FIFO, as ``serve --realtime``), open the page, measure
    every ``interval_s`` for ``seconds``; the samples and the baseline."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise ConfigError("bench --web needs Playwright (pip install -r requirements.lock)") from None
    chromium = os.environ.get("MOLDOSC_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise ConfigError("bench --web needs Chromium: apt-get install chromium, or set MOLDOSC_CHROMIUM")
    from moldosc.serve.server import REALTIME_PRIORITY
    from moldosc.serve.testbed import open_testbed
    from moldosc.serve.users import Account
    from moldosc.serve.web.server import WebOptions

    with tempfile.TemporaryDirectory() as tmp:
        web = WebOptions(endpoint="127.0.0.1:0", users={"op": Account("operator", PASSWORD, hashed=False)},
                         cert_dir=Path(tmp) / "certs", any_port=True)
        bed = open_testbed(load_preset("nucor-testbed"), "imc", 1000.0, web=web,
                           realtime_priority=REALTIME_PRIORITY if realtime else None)
        try:
            time.sleep(2.0)
            quiet = min(30.0, interval_s)
            before = bed.session.status()
            time.sleep(quiet)
            baseline = _difference(before, bed.session.status()) | {"scheduling": before["scheduling"]}
            before = bed.session.status()
            assert bed.web is not None
            url = bed.web.url
            baseline["plain_client"] = _plain_client(url, quiet) | _difference(before, bed.session.status())
            with _browser_failures(chromium), sync_playwright() as playwright:
                browser = playwright.chromium.launch(executable_path=chromium, args=[
                    "--no-sandbox", "--enable-precise-memory-info", "--js-flags=--expose-gc"])
                page = browser.new_page(viewport={"width": 1400, "height": 950})
                page.goto(url + "login")
                page.fill("input[name=user]", "op")
                page.fill("input[name=password]", PASSWORD)
                page.click("#login button[type=submit]")
                page.wait_for_url(url)
                page.wait_for_function("() => Boolean(window.moldoscView && window.moldoscView.frames > 5)",
                                       timeout=FIRST_FRAMES_S * 1e3)
                page.fill("#window", str(WINDOW_S))
                page.dispatch_event("#window", "change")
                samples = _measure(page, bed, seconds, interval_s, progress)
                browser.close()
        finally:
            bed.stop()
    return samples, baseline


def _difference(before: dict, after: dict) -> dict:
    return {"seconds": after["sim_time_s"] - before["sim_time_s"], "late_steps": after["late_steps"] -
            before["late_steps"], "steps": after["steps"] - before["steps"]}


def _plain_client(url: str, seconds: float) -> dict:
    """A WebSocket client that logs in and reads 10 s frames without drawing them: the server's own cost."""
    import http.client
    import json
    import urllib.parse

    from websockets.sync.client import connect
    from websockets.typing import Origin

    parts = urllib.parse.urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname or "127.0.0.1", parts.port, timeout=10)
    conn.request("GET", "/login")
    response = conn.getresponse()
    token = response.read().decode().split('name="token" value="')[1].split('"')[0]
    cookie = str(response.getheader("set-cookie")).split(";")[0]
    conn.request("POST", "/login", urllib.parse.urlencode({"token": token, "user": "op", "password": PASSWORD}),
                 {"content-type": "application/x-www-form-urlencoded", "cookie": cookie})
    session = conn.getresponse()
    session.read()
    frames, received = 0, 0
    with connect(url.replace("http", "ws") + "ws", origin=Origin(url.rstrip("/")),
                 additional_headers={"Cookie": str(session.getheader("set-cookie")).split(";")[0]}) as ws:
        ws.send(json.dumps({"type": "view", "window_s": WINDOW_S, "columns": 900}))
        stop = time.monotonic() + seconds
        while time.monotonic() < stop:
            text = ws.recv(timeout=5)
            frames += '"type": "frame"' in text[:40]
            received += len(text)
    return {"frames_per_s": frames / seconds, "kb_per_frame": received / max(frames, 1) / 1e3}


def _measure(page, bed, seconds: float, interval_s: float, progress) -> list[WebSample]:
    start = time.monotonic()
    page.evaluate(_READ)
    frames0 = page.evaluate("window.moldoscView.frames")
    status0 = bed.session.status()
    samples: list[WebSample] = []
    while time.monotonic() - start < seconds:
        time.sleep(min(interval_s, seconds - (time.monotonic() - start)))
        page.evaluate("() => { if (window.gc) window.gc(); }")
        got = page.evaluate(_READ)
        status = bed.session.status()
        now = time.monotonic() - start
        gaps = np.array(got["gaps"]) if got["gaps"] else np.array([np.nan])
        median = float(np.nanmedian(gaps))
        render = np.array(got["render"]) if got["render"] else np.array([np.nan])
        elapsed = now - (samples[-1].at_s if samples else 0.0)
        samples.append(WebSample(
            at_s=now, frames_per_s=(got["frames"] - frames0) / elapsed, paint_median_ms=median,
            dropped_frames=int(np.sum(gaps > 1.5 * median)), paints=int(gaps.size),
            render_median_ms=float(np.nanmedian(render)), render_p99_ms=float(np.nanpercentile(render, 99)),
            long_tasks=int(got["longTasks"]), heap_mb=None if got["heap"] is None else got["heap"] / 2**20,
            late_steps=status["late_steps"] - status0["late_steps"], steps=status["steps"] - status0["steps"],
            lateness_p999_us=1e6 * status["lateness_p999_s"]))
        frames0, status0 = got["frames"], status
        if progress is not None:
            progress(now / seconds)
    return samples


def web_table(samples: list[WebSample], baseline: dict) -> str:
    plain = baseline["plain_client"]
    lines = [f"the loop: {baseline['scheduling']}",
             f"no page: {baseline['steps']} steps, {baseline['late_steps']} late "
             f"({100 * baseline['late_steps'] / max(baseline['steps'], 1):.2f} %)",
             f"a plain WebSocket client (no drawing): {plain['frames_per_s']:.1f} frames/s of "
             f"{plain['kb_per_frame']:.0f} kB; {plain['steps']} steps, {plain['late_steps']} late "
             f"({100 * plain['late_steps'] / max(plain['steps'], 1):.2f} %)",
             "headless Chromium on the same machine:",
             f"{'t [s]':>7s} {'frames/s':>9s} {'paint [ms]':>11s} {'dropped':>8s} {'paints':>7s} "
             f"{'draw med/p99 [ms]':>18s} {'long tasks':>11s} {'JS heap [MB]':>13s} {'late steps':>11s}"]
    for s in samples:
        heap = "–" if s.heap_mb is None else f"{s.heap_mb:.2f}"
        lines.append(f"{s.at_s:7.0f} {s.frames_per_s:9.1f} {s.paint_median_ms:11.2f} {s.dropped_frames:8d} "
                     f"{s.paints:7d} {s.render_median_ms:8.2f} / {s.render_p99_ms:6.2f} {s.long_tasks:11d} "
                     f"{heap:>13s} {s.late_steps:6d} ({100 * s.late_steps / max(s.steps, 1):.1f} %)")
    lines.append(f"window {WINDOW_S:g} s of 1 kHz data (10 000 samples a trace), 1400 px wide; paints counted from "
                 "the last 4000 of each interval (66 s at 60 Hz); long tasks cumulative")
    return "\n".join(lines)
