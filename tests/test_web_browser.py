"""The web view in a real browser: Debian's Chromium driven by Playwright (pytest-playwright's browser,
pointed at the system's executable). The page loads and draws; its mold trace is the recording's; an
operator's frequency change reaches the plant (OPC UA and the trace); a viewer changes nothing (the page
and the WebSocket refuse); a wrong password and a bad value are refused with their reason; a replay shows
``simulate``'s t_N. Screenshots go to test-artifacts/web/ (look at them)."""

import asyncio
import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("playwright")
pytest.importorskip("uvicorn")

from moldosc.cli import main  # noqa: E402
from moldosc.config import load_preset  # noqa: E402
from moldosc.serve.decimate import column_extremes  # noqa: E402
from moldosc.serve.opcua import OpcUaOptions  # noqa: E402
from moldosc.serve.testbed import open_testbed  # noqa: E402
from moldosc.serve.users import Account  # noqa: E402
from moldosc.serve.web.server import WebOptions, WebServer  # noqa: E402
from moldosc.serve.web.sources import Recording, estimate_frequency  # noqa: E402

CHROMIUM = os.environ.get("MOLDOSC_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts" / "web"
PASSWORD = "correct horse battery"
USERS = {"op": Account("operator", PASSWORD, hashed=False), "eve": Account("viewer", PASSWORD, hashed=False)}
VIEWPORT = {"width": 1400, "height": 950}


@pytest.fixture(scope="session")
def browser_type_launch_args(browser_type_launch_args):
    if CHROMIUM is None:
        pytest.skip("no Chromium: scripts/test.sh installs Debian's `chromium` where it can (apt-get, as root); "
                    "else set MOLDOSC_CHROMIUM to a Chromium executable")
    return {**browser_type_launch_args, "executable_path": CHROMIUM, "args": ["--no-sandbox"]}


@pytest.fixture(scope="module")
def browser(browser_type_launch_args):
    """Chromium for this module only: Playwright's sync API runs an event loop on this thread while it is
    started, and pytest-playwright's session-wide browser would leave it running under every later test
    (asyncio.run, as the OPC UA tests use, refuses to start inside it). Its launch options are the plugin's
    (``--headed``, ``--slowmo``)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(**browser_type_launch_args)
        yield chromium
        chromium.close()


def _shot(page, name: str) -> bytes:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return page.screenshot(path=str(ARTIFACTS / f"{name}.png"))


def _log_in(browser, url: str, user: str, password: str = PASSWORD):
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    page.goto(url + "login")
    page.fill("input[name=user]", user)
    page.fill("input[name=password]", password)
    page.click("#login button[type=submit]")
    return page


def _wait(page, expression: str, timeout_s: float = 20.0) -> None:
    """Poll ``expression`` in the page until true. (Playwright's wait_for_function evaluates a string with
    eval inside the page, which the view's Content-Security-Policy forbids, as it should.)"""
    deadline = time.monotonic() + timeout_s
    while not page.evaluate(f"() => Boolean({expression})"):
        if time.monotonic() > deadline:
            raise AssertionError(f"not true within {timeout_s} s: {expression}")
        time.sleep(0.05)


def _frames(page, more: int = 5, timeout_s: float = 20.0) -> None:
    """Wait for ``more`` frames beyond those the page has drawn."""
    _wait(page, "window.moldoscView", timeout_s)
    start = page.evaluate("window.moldoscView.frames")
    _wait(page, f"window.moldoscView.frames >= {start + more}", timeout_s)


@pytest.fixture(scope="module")
def testbed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("browser")
    port = _free_port()
    opcua = OpcUaOptions(endpoint=f"opc.tcp://127.0.0.1:{port}/moldosc/", users=USERS, cert_dir=tmp / "server")
    web = WebOptions(endpoint="127.0.0.1:0", users=USERS, cert_dir=tmp / "server", any_port=True)
    bed = open_testbed(load_preset("nucor-testbed"), "imc", 1000.0, record=True, opcua=opcua, web=web)
    bed.session.start_recording(tmp / "session.h5")
    yield bed, tmp
    if bed.session.realtime is not None and not getattr(bed, "stopped", False):
        bed.stop()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_wrong_password_is_refused_on_the_page(browser, testbed):
    bed, _ = testbed
    page = _log_in(browser, bed.web.url, "op", "not the password")
    assert page.url.endswith("/login")
    assert "wrong user name or password" in page.text_content("#message")
    _shot(page, "login-refused")
    page.context.close()


def test_the_page_loads_and_its_plots_move(browser, testbed):
    bed, tmp = testbed
    page = _log_in(browser, bed.web.url, "op")
    page.wait_for_url(bed.web.url)
    _frames(page, 30)
    _wait(page, "window.moldoscView.lastAnalysis !== null", 30)
    first = _shot(page, "live-1")
    time.sleep(1.0)
    _frames(page)
    second = _shot(page, "live-2")
    assert first != second  # the traces moved on
    page.context.close()


def test_an_operators_frequency_reaches_the_plant_and_a_bad_value_shows_its_reason(browser, testbed):
    bed, tmp = testbed
    page = _log_in(browser, bed.web.url, "op")
    page.wait_for_url(bed.web.url)
    _frames(page)
    field = page.locator("#inputs input[name=frequency]")
    field.fill("99")
    page.click("#inputs button[data-input=frequency]")
    _wait(page, "document.getElementById('control-message').textContent.includes('allowed')")
    reason = page.text_content("#control-message")
    assert "reference_frequency = 99: allowed" in reason and "Hz" in reason
    _shot(page, "bad-value")
    amplitude = page.locator("#inputs input[name=amplitude]")
    amplitude.fill("")  # an empty field is no number: refused, never read as 0
    page.click("#inputs button[data-input=amplitude]")
    _wait(page, "document.getElementById('control-message').textContent.includes('finite number')")
    assert bed.controls.values()["amplitude"] == pytest.approx(3e-3)
    field.fill("4.8")
    page.click("#inputs button[data-input=frequency]")
    _wait(page, "document.getElementById('control-message').textContent === 'applied'")
    assert bed.controls.values()["frequency"] == 4.8
    assert _opcua_frequency(bed, tmp) == pytest.approx(4.8)
    time.sleep(3.0)  # a 2 s window of the new frequency
    _frames(page)
    frame = page.evaluate("window.moldoscView.lastFrame")
    n = frame["columns"]
    centres = frame["start"] + (np.arange(n) + 0.5) * (frame["end"] - frame["start"]) / n
    high = np.array([np.nan if v is None else v for v in frame["traces"]["mold"]["high"]])
    ok = np.isfinite(high)
    assert estimate_frequency(centres[ok], high[ok], periods=6) == pytest.approx(4.8, rel=0.02)
    _shot(page, "frequency-changed")
    bed.controls.set("frequency", 4.6)
    page.context.close()


def _opcua_frequency(bed, tmp) -> float:
    from test_serve_opcua import _connect, _nodes

    async def read():
        # The server's node shows what another door set within its update period.
        await asyncio.sleep(0.2)
        client = await _connect(bed.opcua.options.endpoint, tmp, user="op")
        try:
            _, node = await _nodes(client)
            return await (await node("Inputs", "reference_frequency")).read_value()
        finally:
            await client.disconnect()

    # Playwright's sync API holds this thread's event loop: the OPC UA client runs on one of its own.
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, read()).result(timeout=60)


def test_a_viewer_sees_the_plant_and_can_change_nothing(browser, testbed):
    bed, _ = testbed
    page = _log_in(browser, bed.web.url, "eve")
    page.wait_for_url(bed.web.url)
    _frames(page)
    controls = page.locator("#controls button, #controls input")
    assert controls.count() >= 8
    assert all(controls.nth(i).is_disabled() for i in range(controls.count()))
    assert page.is_visible("#viewer-note")
    before = bed.controls.values()
    # The page's own socket, as a script in it would use it: refused by the server too.
    reply = page.evaluate("""() => new Promise((resolve) => {
        const csrf = document.querySelector('meta[name="csrf"]').content;
        const ws = new WebSocket(`ws://${location.host}/ws`);
        ws.onmessage = (event) => {
          const m = JSON.parse(event.data);
          if (m.type === "hello") ws.send(JSON.stringify({type: "control", name: "frequency", value: 4.8, csrf}));
          if (m.type === "result" && m.request === "control") { ws.close(); resolve(m); }
        };
      })""")
    assert reply["ok"] is False and "viewer role" in reply["reason"]
    assert bed.controls.values() == before
    _shot(page, "viewer")
    page.context.close()


def test_a_replay_shows_simulates_negative_strip_time(browser, tmp_path):
    out = tmp_path / "run.h5"
    assert main(["simulate", "nucor-testbed", "--out", str(out)]) in (0, None)
    recording = Recording.read(out)
    expected = recording.summary["casting"]["negative_strip_time_s"]
    server = WebServer(recording, WebOptions(endpoint="127.0.0.1:0", users=USERS, cert_dir=tmp_path / "certs",
                                             any_port=True))
    server.start()
    try:
        page = _log_in(browser, server.url, "eve")
        page.wait_for_url(server.url)
        _frames(page)
        assert page.is_visible("#replay") and not page.is_visible("#controls")
        end = recording.span[1]
        page.evaluate(f"""() => {{ const s = document.getElementById('slider'); s.value = {end!r};
                                  s.dispatchEvent(new Event('input')); }}""")
        _wait(page, f"window.moldoscView.lastFrame && window.moldoscView.lastFrame.end >= {end - 1e-6}"
                    " && window.moldoscView.lastAnalysis !== null")
        time.sleep(1.2)  # the analysis of the new position
        _frames(page)
        analysis = page.evaluate("window.moldoscView.lastAnalysis")
        assert analysis["negative_strip"]["mean_s"] == pytest.approx(expected, abs=1e-6)
        shown = page.text_content("#strip-summary")
        assert f"{expected * 1e3:.3f} ms" in shown
        _shot(page, "replay")
    finally:
        server.stop()
    assert math.isfinite(expected) and json.dumps(analysis)


def test_the_mold_trace_on_the_page_is_the_recorded_signal(browser, testbed):
    """Last in this module: it ends the session to complete its recording."""
    import h5py

    bed, tmp = testbed
    page = _log_in(browser, bed.web.url, "op")
    page.wait_for_url(bed.web.url)
    _frames(page, 10)
    frame = page.evaluate("window.moldoscView.lastFrame")
    page.context.close()
    status = bed.stop()
    bed.stopped = True
    bed.session.write_recording(tmp / "session.h5", status)
    with h5py.File(tmp / "session.h5", "r") as f:
        t, mold = f["signals/time"][:], f["signals/mold"][:]
    ext = column_extremes(t, mold, frame["start"], frame["end"], frame["columns"])
    low = np.array([np.nan if v is None else v for v in frame["traces"]["mold"]["low"]]) * frame["unit"]
    high = np.array([np.nan if v is None else v for v in frame["traces"]["mold"]["high"]]) * frame["unit"]
    both = np.isfinite(ext.low) & np.isfinite(low)
    # The same columns hold samples (a window that begins before the session's first step has empty ones).
    np.testing.assert_array_equal(np.isfinite(low), np.isfinite(ext.low))
    assert both.sum() > 0.3 * frame["columns"]
    # Sent in whole nanometres: equal to that, column by column.
    np.testing.assert_allclose(low[both], ext.low[both], atol=5e-10, rtol=0)
    np.testing.assert_allclose(high[both], ext.high[both], atol=5e-10, rtol=0)
    assert np.nanmax(high) - np.nanmin(low) > 1e-3  # the mold's stroke, not a flat line
