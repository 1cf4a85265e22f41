"""The web view without a browser: what it computes (frames against brute force and the analyses), who may
log in (sessions, lockout, CSRF), and its HTTP and WebSocket doors tried by a plain client (websockets,
urllib) as a careless or hostile one would. The page itself is tried in Chromium (test_web_browser.py)."""

import contextlib
import http.client
import json
import math
import ssl
import time
import urllib.parse

import numpy as np
import pytest

from moldosc.analysis.casting import casting_metrics
from moldosc.config import load_preset
from moldosc.errors import ConfigError
from moldosc.serve.controls import ControlRefused
from moldosc.serve.testbed import open_testbed
from moldosc.serve.users import Account
from moldosc.serve.web.auth import IDLE_S, LoginRefused, WebSessions
from moldosc.serve.web.frames import History, Plot, ViewRequest, analysis_of, check_view, traces_of
from moldosc.serve.web.server import WebOptions, WebServer, check_web_cert_dir
from moldosc.serve.web.sources import estimate_frequency

websockets = pytest.importorskip("websockets")
pytest.importorskip("uvicorn")
from websockets.sync.client import connect  # noqa: E402

PASSWORD = "correct horse battery"
USERS = {"op": Account("operator", PASSWORD, hashed=False), "eve": Account("viewer", PASSWORD, hashed=False)}
PLOT = Plot(casting_speed=0.02, lever=-1.3, intended=False, filter_frequencies=(9.2,), design_frequency_hz=4.6,
            filters_follow=False)


def _signals(f=4.6, rate=1000.0, seconds=4.0, stroke=3e-3):
    t = np.arange(int(seconds * rate)) / rate
    w = 2 * math.pi * f
    piston = stroke * np.sin(w * t) + 0.1 * stroke * np.sin(3 * w * t)
    mold = -1.3 * piston
    return {"time": t, "reference": stroke * np.sin(w * t), "piston": piston, "mold": mold,
            "mold_velocity": -1.3 * stroke * w * (np.cos(w * t) + 0.3 * np.cos(3 * w * t))}


# -- frames ---------------------------------------------------------------------------------------

def test_a_window_keeps_every_peak_of_its_columns():
    s = _signals()
    s["mold"][1234] = 0.05  # a one-sample spike
    end, view = 2.0, ViewRequest(window_s=1.5, columns=97)
    frame = traces_of(s, end, view, PLOT)
    start = end - view.window_s
    edges = start + np.arange(view.columns + 1) * view.window_s / view.columns
    for k in range(view.columns):
        inside = (s["time"] >= edges[k]) & (s["time"] < edges[k + 1])
        assert frame["traces"]["mold"]["high"][k] * frame["unit"] == pytest.approx(s["mold"][inside].max(), abs=1e-9)
        assert frame["traces"]["mold"]["low"][k] * frame["unit"] == pytest.approx(s["mold"][inside].min(), abs=1e-9)
    assert max(frame["traces"]["mold"]["high"]) * frame["unit"] == pytest.approx(0.05)
    json.dumps(frame, allow_nan=False)


def test_the_intended_mold_motion_is_the_reference_through_the_lever_about_the_molds_mean():
    import dataclasses

    s = _signals()
    s["mold"] = s["mold"] - 3e-3  # the static sag
    frame = traces_of(s, 3.0, ViewRequest(window_s=2.0, columns=50), dataclasses.replace(PLOT, intended=True))
    inside = (s["time"] >= 1.0) & (s["time"] < 3.0)
    expected = -1.3 * (s["reference"][inside] - s["reference"][inside].mean()) + s["mold"][inside].mean()
    high = np.array(frame["traces"]["intended"]["high"]) * frame["unit"]
    assert high.max() == pytest.approx(expected.max(), abs=2e-9)
    low = np.array(frame["traces"]["intended"]["low"]) * frame["unit"]
    assert np.mean((high + low) / 2) == pytest.approx(-3e-3, abs=1e-4)
    assert "intended" not in traces_of(s, 3.0, ViewRequest(window_s=2.0, columns=50), PLOT)["traces"]


def test_the_negative_strip_is_where_the_mold_moves_down_faster_than_the_strand():
    s = _signals()
    frame = traces_of(s, 4.0, ViewRequest(window_s=3.0, columns=300), PLOT)
    v, t = s["mold_velocity"], s["time"]
    for a, b in frame["strips"]:
        mid = (t > a + 2e-3) & (t < b - 2e-3)
        assert (v[mid] < -PLOT.casting_speed).all()
        assert b > a
    outside = np.ones_like(t, bool)
    for a, b in frame["strips"]:
        outside &= ~((t >= a - 1e-3) & (t <= b + 1e-3))
    assert (v[outside & (t >= 1.0)] >= -PLOT.casting_speed).all()


def test_the_analysis_gives_casting_metrics_own_t_n_and_the_spectral_lines():
    s = _signals(seconds=4.0)
    a = analysis_of(s, 4.6, PLOT)
    cm = casting_metrics(s["time"], s["mold_velocity"], 4.6, PLOT.casting_speed, periods=10)
    assert a["negative_strip"]["cycles"] == pytest.approx(cm.negative_strip_times.tolist(), abs=0)
    h = {row["order"]: row for row in a["harmonics"]}
    assert h[1]["piston_m"] == pytest.approx(3e-3, rel=1e-6) and h[3]["piston_m"] == pytest.approx(3e-4, rel=1e-5)
    assert h[2]["filter"] and not h[3]["filter"]
    f, amp = np.array(a["spectrum"]["frequency_hz"]), np.array(a["spectrum"]["piston"])
    assert f[np.argmax(amp)] == pytest.approx(4.6, abs=0.1)
    # Too short a history (11.5 periods needed) gives nothing, not an error.
    assert analysis_of(_signals(seconds=2.0), 4.6, PLOT) is None


def test_the_history_keeps_the_newest_and_starts_afresh_when_time_goes_back():
    h = History(rate_hz=100.0, seconds=1.0)
    for k in range(10):
        t = np.arange(k * 30, (k + 1) * 30) / 100.0
        h.append(np.vstack([t] + [t * 0 + k] * 4))
    times = h.signals()["time"]
    assert times.size == h.capacity and times[-1] == pytest.approx(2.99) and (np.diff(times) > 0).all()
    h.append(np.vstack([np.array([0.0, 0.01])] + [np.zeros(2)] * 4))  # a reset
    assert h.signals()["time"].tolist() == [0.0, 0.01]


def test_a_reset_within_one_drained_block_starts_the_history_afresh_where_time_went_back():
    """Before, a Reset between two drains of the tap left the samples before it in the history, their times
    mixed with the new run's (0.0 … 0.2, 0.0 … 0.1): two crossings at one time, and `estimate_frequency`
    divided by zero (`RuntimeWarning: divide by zero` in the log after each Reset)."""
    import warnings

    h = History(rate_hz=1000.0, seconds=1.0)
    before = np.arange(0, 200) / 1000.0
    h.append(np.vstack([before] + [np.sin(2 * np.pi * 40 * before)] * 4))
    t = np.concatenate([np.arange(200, 230), np.arange(0, 100)]) / 1000.0  # reset at 0.23 s
    h.append(np.vstack([t] + [np.sin(2 * np.pi * 40 * t)] * 4))
    times = h.signals()["time"]
    assert times[0] == 0.0 and times.size == 100 and (np.diff(times) > 0).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert estimate_frequency(times, h.signals()["piston"]) == pytest.approx(40, rel=1e-2)


def test_a_frequency_is_estimated_from_the_crossings():
    s = _signals(f=1.7, seconds=10.0)
    assert estimate_frequency(s["time"], s["reference"]) == pytest.approx(1.7, rel=1e-4)
    assert estimate_frequency(s["time"], np.zeros_like(s["time"])) is None


@pytest.mark.parametrize("window, columns, key", [(0.0, 600, "window_s"), (61, 600, "window_s"),
                                                  (float("nan"), 600, "window_s"), ("2", 600, "window_s"),
                                                  (2, 15, "columns"), (2, 600.5, "columns"), (2, True, "columns"),
                                                  (2, 10 ** 6, "columns")])
def test_a_view_outside_what_the_history_and_a_screen_hold_is_refused(window, columns, key):
    with pytest.raises(ConfigError, match=key):
        check_view(window, columns)


# -- sessions -------------------------------------------------------------------------------------

class _Clock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


def test_logins_sessions_lockout_and_csrf():
    clock = _Clock()
    web = WebSessions(dict(USERS), None, clock=clock)
    token, login = web.login("op", PASSWORD, "10.0.0.1:5")
    assert login.role == "operator" and web.session(token) is login
    assert login.checks(login.csrf) and not login.checks("x") and not login.checks(None)
    for user in ("op", "nobody"):
        with pytest.raises(LoginRefused, match="wrong user name or password"):
            web.login(user, "wrong", "10.0.0.2:5")
    for port in range(5):  # from anywhere
        with pytest.raises(LoginRefused):
            web.login("eve", "wrong", f"10.0.0.{2 + port}:{6 + port}")
    # The fifth refusal of that account within the minute locks it out: even the right password is refused;
    # another account from the same hosts is not (the host locks only after HOST_ATTEMPTS).
    with pytest.raises(LoginRefused, match="try again in"):
        web.login("eve", PASSWORD, "10.0.0.2:5")
    assert web.refused_logins == 8
    web.login("op", PASSWORD, "10.0.0.2:9")
    clock.now += IDLE_S + 1
    assert web.session(token) is None
    with pytest.raises(LoginRefused, match="anonymous"):
        web.anonymous("10.0.0.9:1")


def test_a_session_ends_when_its_account_changes_role():
    users = dict(USERS)
    web = WebSessions(users, None)
    token, _ = web.login("op", PASSWORD, None)
    users["op"] = Account("viewer", PASSWORD, hashed=False)
    assert web.session(token) is None


def test_a_cert_dir_others_may_write_or_a_half_key_pair_is_refused(tmp_path):
    folder = tmp_path / "certs"
    folder.mkdir(mode=0o700)
    (folder / "web-key.pem").write_text("x")
    with pytest.raises(ConfigError, match="without web-cert.pem"):
        check_web_cert_dir(folder, https=True)
    folder.chmod(0o777)
    with pytest.raises(ConfigError, match="others can write"):
        check_web_cert_dir(folder, https=False)


# -- the doors, tried by a plain client -------------------------------------------------------------

@pytest.fixture(scope="module")
def served(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("web")
    web = WebOptions(endpoint="127.0.0.1:0", users=USERS, cert_dir=tmp / "certs", any_port=True)
    testbed = open_testbed(load_preset("nucor-testbed"), "imc", 1000.0, web=web)
    yield testbed, tmp
    testbed.stop()


def _http(url, method="GET", path="/", body=None, headers=None):
    parts = urllib.parse.urlsplit(url)
    if parts.scheme == "https":
        conn = http.client.HTTPSConnection(parts.hostname, parts.port, timeout=10,
                                           context=ssl._create_unverified_context())
    else:
        conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=10)
    conn.request(method, path, body=body, headers=headers or {})
    response = conn.getresponse()
    return response, response.read().decode("utf-8", "replace")


def _login(url, user="op", password=PASSWORD):
    """The session cookie of a login through the form, as a browser makes it."""
    response, page = _http(url, path="/login")
    token = page.split('name="token" value="')[1].split('"')[0]
    cookie = response.getheader("set-cookie").split(";")[0]
    body = urllib.parse.urlencode({"token": token, "user": user, "password": password})
    response, _ = _http(url, "POST", "/login", body, {"content-type": "application/x-www-form-urlencoded",
                                                       "cookie": cookie})
    return response


def _session_cookie(url, user="op"):
    response = _login(url, user)
    assert response.status == 303, response.status
    return response.getheader("set-cookie").split(";")[0]


def _ws(url, cookie=None, origin=None):
    headers = {"Cookie": cookie} if cookie else {}
    return connect(url.replace("http", "ws") + "ws", additional_headers=headers,
                   origin=origin or url.rstrip("/"), open_timeout=10)


def _until(ws, kind, request=None, timeout=10.0):
    stop = time.monotonic() + timeout
    while time.monotonic() < stop:
        message = json.loads(ws.recv(timeout=timeout))
        if message["type"] == kind and (request is None or message.get("request") == request):
            return message
    raise AssertionError(f"no {kind} message in {timeout} s")


def test_the_page_needs_a_login_and_every_response_is_locked_down(served):
    testbed, _ = served
    url = testbed.web.url
    response, _ = _http(url)
    assert response.status == 303 and response.getheader("location") == "/login"
    response, page = _http(url, path="/login")
    csp = response.getheader("content-security-policy")
    assert "script-src 'self'" in csp and "frame-ancestors 'none'" in csp and "unsafe-inline" not in csp
    assert response.getheader("x-content-type-options") == "nosniff"
    cookie = response.getheader("set-cookie")
    assert "HttpOnly" in cookie and "SameSite=strict" in cookie.replace("Strict", "strict")
    login = _login(url)
    session = login.getheader("set-cookie")
    assert login.status == 303 and "HttpOnly" in session and "moldosc_session=" in session
    response, page = _http(url, headers={"cookie": session.split(";")[0]})
    assert response.status == 200 and 'name="csrf"' in page and "operator" in page
    assert _http(url, path="/static/../auth.py")[0].status == 404
    assert _http(url, path="/static/uPlot.iife.min.js")[0].status == 200


def test_a_wrong_password_a_forged_form_and_a_flood_are_refused_and_audited(served):
    testbed, tmp = served
    url = testbed.web.url
    before = testbed.web.refused_logins
    assert _login(url, "op", "not the password").status == 401
    body = urllib.parse.urlencode({"token": "forged", "user": "op", "password": PASSWORD})
    response, page = _http(url, "POST", "/login", body, {"content-type": "application/x-www-form-urlencoded"})
    assert response.status == 400 and "log in again" in page
    response, _ = _http(url, "POST", "/login", "x" * 10_000, {"content-type": "application/x-www-form-urlencoded"})
    assert response.status == 413
    assert testbed.web.refused_logins == before + 1
    audit = [json.loads(line) for line in (tmp / "certs" / "audit.jsonl").read_text().splitlines()]
    assert any(e["event"] == "web login" and e["result"] == "refused" and e["user"] == "op" for e in audit)


def test_a_websocket_without_a_session_or_from_another_origin_gets_nothing(served):
    testbed, _ = served
    url = testbed.web.url
    with _ws(url) as ws:
        with pytest.raises(websockets.exceptions.ConnectionClosed) as closed:
            ws.recv(timeout=5)
    assert closed.value.rcvd.code == 4401
    with pytest.raises((websockets.exceptions.InvalidStatus, websockets.exceptions.ConnectionClosed)):
        with _ws(url, _session_cookie(url), origin="http://evil.example") as ws:
            ws.recv(timeout=5)


def test_controls_need_the_operator_role_and_the_csrf_token_and_bad_values_give_their_reason(served):
    testbed, _ = served
    url = testbed.web.url
    with _ws(url, _session_cookie(url, "eve")) as ws:
        hello = _until(ws, "hello")
        assert hello["role"] == "viewer"
        ws.send(json.dumps({"type": "control", "name": "frequency", "value": 4.7, "csrf": "whatever"}))
        refused = _until(ws, "result", "control")
        assert not refused["ok"] and "viewer role" in refused["reason"]
    cookie = _session_cookie(url)
    response, page = _http(url, headers={"cookie": cookie})
    csrf = page.split('name="csrf" content="')[1].split('"')[0]
    with _ws(url, cookie) as ws:
        _until(ws, "hello")
        ws.send(json.dumps({"type": "control", "name": "frequency", "value": 4.7}))
        assert "CSRF" in _until(ws, "result", "control")["reason"]
        for value, why in ((99.0, "reference_frequency = 99: allowed"), ("4.7", "finite number"),
                           (float("inf"), "finite number"), (None, "finite number")):
            ws.send(json.dumps({"type": "control", "name": "frequency", "value": value, "csrf": csrf}))
            result = _until(ws, "result", "control")
            assert not result["ok"] and why in result["reason"], result
        ws.send("not json")
        assert "JSON object" in _until(ws, "result")["reason"]
        ws.send(json.dumps({"type": "control", "name": "frequency", "value": 4.7, "csrf": csrf}))
        assert _until(ws, "result", "control")["ok"]
        assert testbed.controls.values()["frequency"] == 4.7
        ws.send(json.dumps({"type": "action", "name": "restore", "csrf": csrf}))
        assert "nothing saved" in _until(ws, "result", "action")["reason"]
    testbed.controls.set("frequency", 4.6)
    with pytest.raises(ControlRefused, match="allowed"):
        testbed.controls.set("frequency", 99.0)


def test_frames_come_at_the_frame_rate_and_a_reader_that_stops_does_not_hold_the_loop(served):
    testbed, _ = served
    url = testbed.web.url
    cookie = _session_cookie(url)
    with _ws(url, cookie) as _frozen, _ws(url, cookie) as ws:  # the first connects, then never reads
        _until(ws, "hello")
        ws.send(json.dumps({"type": "view", "window_s": 10, "columns": 800}))
        _until(ws, "result", "view")
        steps = testbed.session.status()["steps"]
        start, frames = time.monotonic(), []
        while time.monotonic() - start < 3.0:
            message = json.loads(ws.recv(timeout=5))
            if message["type"] == "frame":
                frames.append(message)
        elapsed = time.monotonic() - start
        assert len(frames) >= 2 * elapsed  # a rate (not asserted: 25 Hz) that shows frames keep coming
        last = frames[-1]
        assert last["columns"] == 800 and last["end"] - last["start"] == pytest.approx(10)
        assert len(last["traces"]["mold"]["high"]) == 800
        # The loop kept stepping: wall time × rate, less what a busy machine loses (stalls are reported).
        assert testbed.session.status()["steps"] - steps > 0.5 * 1000 * elapsed


def test_a_flood_of_messages_closes_the_page(served):
    testbed, _ = served
    url = testbed.web.url
    with _ws(url, _session_cookie(url)) as ws:
        _until(ws, "hello")
        with pytest.raises(websockets.exceptions.ConnectionClosed) as closed:
            for _ in range(500):
                ws.send(json.dumps({"type": "view", "window_s": 2, "columns": 600}))
            while True:
                ws.recv(timeout=5)
    assert closed.value.rcvd.code == 1008


def test_beyond_loopback_the_view_is_https_with_a_certificate_made_private(tmp_path):
    session_source = type("S", (), {"plot": PLOT})()
    server = WebServer(session_source, WebOptions(endpoint="127.0.0.1:0", users=USERS, cert_dir=tmp_path / "certs",
                                                  allow_remote=True, any_port=True))
    server.start()
    try:
        assert server.url.startswith("https://") and len(server.fingerprint.split(":")) == 32
        assert (tmp_path / "certs" / "web-key.pem").stat().st_mode & 0o077 == 0
        response = _login(server.url)
        cookie = response.getheader("set-cookie")
        assert response.status == 303 and "__Host-moldosc_session=" in cookie and "Secure" in cookie
        assert "max-age" in (response.getheader("strict-transport-security") or "")
    finally:
        server.stop()


def test_no_users_no_web_view():
    with pytest.raises(ConfigError, match="no web view users"):
        WebServer(None, WebOptions(endpoint="127.0.0.1:0", any_port=True))
    with pytest.raises(ConfigError, match="allow_remote"):
        WebServer(None, WebOptions(endpoint="0.0.0.0:0", users=USERS, any_port=True))


# -- what a hostile client tried (the independent tester's findings) --------------------------------

def test_a_request_naming_another_host_is_refused_dns_rebinding(served):
    testbed, _ = served
    url = testbed.web.url
    response, _ = _http(url, path="/login", headers={"host": "evil.example:80"})
    assert response.status == 421
    assert _http(url, path="/login", headers={"host": "localhost:1"})[0].status == 200
    with pytest.raises((websockets.exceptions.InvalidStatus, websockets.exceptions.InvalidMessage,
                        websockets.exceptions.ConnectionClosed)):
        with connect(url.replace("http", "ws") + "ws", additional_headers={"Host": "evil.example"},
                     origin="http://evil.example", open_timeout=5) as ws:
            ws.recv(timeout=5)


def test_malformed_messages_get_a_reason_or_a_close_code_never_a_crash(served):
    testbed, tmp = served
    url = testbed.web.url
    cookie = _session_cookie(url)
    with _ws(url, cookie) as ws:
        _until(ws, "hello")
        ws.send("[" * 2000 + "]" * 2000)  # nested deeper than the parser goes, within 4 kB
        assert "JSON object" in _until(ws, "result")["reason"]
        ws.send(json.dumps({"type": "view", "window_s": 10 ** 400, "columns": 600}))
        assert "window_s" in _until(ws, "result", "view")["reason"]
        ws.send('{"type": "control", "name": "frequency", "value": "\\ud800", "csrf": "bad"}')
        assert "CSRF" in _until(ws, "result", "control")["reason"]
        ws.send('{"type": "control", "name": "frequency", "value": 4.7, "csrf": "\\ud800"}')
        assert "CSRF" in _until(ws, "result", "control")["reason"]
        csrf = _http(url, headers={"cookie": cookie})[1].split('name="csrf" content="')[1].split('"')[0]
        for name in ([1], {"a": 1}, None, "u", "nope"):  # unhashable, missing, the valve's, unknown
            ws.send(json.dumps({"type": "control", "name": name, "value": 1.0, "csrf": csrf}))
            assert "the web view's inputs are amplitude, frequency, zeta" in _until(ws, "result", "control")["reason"]
        ws.send(b"\x00binary")
        with pytest.raises(websockets.exceptions.ConnectionClosed) as closed:
            while True:
                ws.recv(timeout=5)
    assert closed.value.rcvd.code == 1003
    audit = (tmp / "certs" / "audit.jsonl").read_text(encoding="utf-8")
    assert "\\\\ud800" in audit or "\\ud800" in audit


def test_a_viewer_cannot_take_every_page_nor_end_the_operators_session(served):
    from moldosc.serve.web.clients import MAX_CLIENTS_PER_USER

    testbed, _ = served
    url = testbed.web.url
    viewer = _session_cookie(url, "eve")
    with contextlib.ExitStack() as stack:
        for _ in range(MAX_CLIENTS_PER_USER):
            _until(stack.enter_context(_ws(url, viewer)), "hello")
        with _ws(url, viewer) as extra:
            with pytest.raises(websockets.exceptions.ConnectionClosed) as closed:
                extra.recv(timeout=5)
        assert closed.value.rcvd.code == 1013 and "this account" in closed.value.rcvd.reason
        with _ws(url, _session_cookie(url)) as ws:
            assert _until(ws, "hello")["role"] == "operator"


def test_sessions_of_one_owner_never_end_anothers():
    from moldosc.serve.web.auth import MAX_ANONYMOUS_SESSIONS, SESSIONS_PER_USER

    web = WebSessions(dict(USERS), None, allow_anonymous=True)
    token, _ = web.login("op", PASSWORD, "10.0.0.1:1")
    anonymous = [web.anonymous(f"10.0.0.9:{port}")[0] for port in range(300)]
    assert web.session(token) is not None
    assert sum(web.session(t) is not None for t in anonymous) == SESSIONS_PER_USER
    # From many addresses: the anonymous sessions have their own bound; an account still logs in.
    many = [web.anonymous(f"10.1.{k // 250}.{k % 250}:1")[0] for k in range(600)]
    assert sum(web.session(t) is not None for t in many) == MAX_ANONYMOUS_SESSIONS
    assert web.login("eve", PASSWORD, "10.0.0.2:1")[1].role == "viewer" and web.session(token) is not None


def test_another_sites_logout_form_logs_nobody_out(served):
    testbed, _ = served
    url = testbed.web.url
    cookie = _session_cookie(url)
    body = urllib.parse.urlencode({"csrf": "forged"})
    response, _ = _http(url, "POST", "/logout", body, {"content-type": "application/x-www-form-urlencoded",
                                                        "cookie": cookie})
    assert response.status == 303 and response.getheader("set-cookie") is None
    assert _http(url, headers={"cookie": cookie})[0].status == 200


def test_idle_connections_are_closed_before_they_can_take_every_place(served, monkeypatch):
    import socket

    import moldosc.serve.web.server as web_server

    monkeypatch.setattr(web_server, "HEADER_TIMEOUT_S", 0.5)
    testbed, _ = served
    parts = urllib.parse.urlsplit(testbed.web.url)
    idle = []
    for kept_alive in (False, True) * 3:
        s = socket.create_connection((parts.hostname, parts.port), timeout=5)
        if kept_alive:  # one whole request first: the deadline starts again after each response
            s.sendall(b"GET /favicon.ico HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            assert s.recv(4096).startswith(b"HTTP/1.1 204")
        s.sendall(b"GET /login HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # and never the end of the headers
        idle.append(s)
    time.sleep(1.5)
    for s in idle:
        assert s.recv(100) == b""  # closed by the server
        s.close()


def test_a_recording_with_a_reset_replays_its_last_run_and_a_foreign_summary_is_refused(tmp_path):
    import h5py

    from moldosc.cli import main
    from moldosc.serve.web.sources import Recording

    out = tmp_path / "run.h5"
    assert main(["simulate", "nucor-testbed", "--duration", "3", "--out", str(out)]) in (0, None)
    with h5py.File(out, "r+") as f:
        t = f["signals/time"][:]
        t[len(t) // 2:] -= t[len(t) // 2]  # the session reset half-way
        f["signals/time"][...] = t
    recording = Recording.read(out)
    assert recording.first_sample == len(t) // 2 and recording.span[0] == 0.0
    with h5py.File(out, "r+") as f:
        f.attrs["summary"] = json.dumps({"casting": [1, 2]})
    with pytest.raises(ConfigError, match="casting.negative_strip_time_s"):
        Recording.read(out)


def test_the_controls_reasons_read_once_and_name_no_unit_for_a_ratio(served):
    testbed, _ = served
    with pytest.raises(ControlRefused) as refused:
        testbed.controls.set("zeta", 2.0)
    assert str(refused.value) == "imc_zeta = 2: allowed 0.001 … 1"  # a ratio: no unit "1" after the range
    with pytest.raises(ControlRefused) as refused:
        testbed.controls.set("zeta", 1.0)  # in its range, but the design's stability check fails
    assert str(refused.value).startswith("imc_zeta = 1: the design's stability check fails")


def _own_view(tmp_path, users=None):
    web = WebOptions(endpoint="127.0.0.1:0", users=users or USERS, cert_dir=tmp_path / "certs", any_port=True)
    return open_testbed(load_preset("nucor-testbed"), "imc", 1000.0, web=web)


def test_one_accounts_wrong_passwords_do_not_lock_another_account_out_on_loopback(tmp_path):
    """Before, on loopback (one host for every local user) 5 wrong passwords for `vw` locked `op` out for
    120 s, and later 22 wrong logins under distinct names locked the host, so `op`, out. Now the account is
    locked, and the host only beyond loopback."""
    from moldosc.serve.logins import ATTEMPTS, HOST_ATTEMPTS

    testbed = _own_view(tmp_path, {**USERS, "vw": Account("viewer", PASSWORD, hashed=False)})
    try:
        url = testbed.web.url
        for _ in range(ATTEMPTS):
            assert _login(url, "vw", "wrong").status == 401
        assert _login(url, "vw", PASSWORD).status == 429  # vw is locked, even with its password
        for _ in range(3):
            assert _login(url, "vw", PASSWORD).status == 429  # tries while locked do not count against the host
        assert _login(url, "op", PASSWORD).status == 303, "op was locked out by vw's wrong passwords"
        for k in range(HOST_ATTEMPTS + 2):
            assert _login(url, f"sprayed{k}", "wrong").status == 401
        assert _login(url, "op", PASSWORD).status == 303, "a spray of names on loopback locked op out"
    finally:
        testbed.stop()


def test_password_checks_run_off_the_event_loop_so_pages_keep_being_served(tmp_path):
    """Before, the scrypt key derivation ran on the server's event loop: 23 logins with fresh names in 8 s
    cut a logged-in page's frames from 201 to 18 (longest gap 1.29 s). Now it runs on a bounded pool; a
    login beyond the pool's fill is refused at once (busy, 429)."""
    import threading

    from moldosc.serve.logins import KDF_PENDING

    testbed = _own_view(tmp_path)
    try:
        url = testbed.web.url
        statuses: list[int] = []

        def spray(k):
            for j in range(3):
                statuses.append(_login(url, f"fresh{k}-{j}", "wrong").status)

        threads = [threading.Thread(target=spray, args=(k,)) for k in range(KDF_PENDING + 2)]
        for t in threads:
            t.start()
        latencies = []
        while any(t.is_alive() for t in threads):
            start = time.monotonic()
            assert _http(url, path="/login")[0].status == 200
            latencies.append(time.monotonic() - start)
            time.sleep(0.01)
        for t in threads:
            t.join()
        latencies.sort()
        median = latencies[len(latencies) // 2]
        print(f"\nGET /login during {len(statuses)} fresh-name logins: median {1e3 * median:.1f} ms, "
              f"worst {1e3 * latencies[-1]:.1f} ms over {len(latencies)}; statuses {sorted(set(statuses))}")
        assert set(statuses) <= {401, 429} and 401 in statuses
        assert latencies[len(latencies) // 2] < 0.1 and latencies[-1] < 0.5
    finally:
        testbed.stop()


def test_a_trickled_body_is_cut_at_its_deadline_and_a_disconnect_logs_no_traceback(tmp_path, caplog, capfd):
    """Before, a POST declaring 4000 bytes and sending 9 stayed open for more than 60 s, and each client that
    went away mid-body left a traceback in the log. The body has a deadline (BODY_TIMEOUT_S); a disconnect
    is no error."""
    import logging
    import socket

    from moldosc.serve.web.app import BODY_TIMEOUT_S

    testbed = _own_view(tmp_path)
    caplog.set_level(logging.INFO)
    try:
        parts = urllib.parse.urlsplit(testbed.web.url)
        head = (f"POST /login HTTP/1.1\r\nHost: 127.0.0.1:{parts.port}\r\nContent-Type: "
                "application/x-www-form-urlencoded\r\nContent-Length: 4000\r\n\r\ntoken=abc").encode()
        with socket.create_connection((parts.hostname, parts.port), timeout=BODY_TIMEOUT_S + 30) as s:
            s.sendall(head)
            start = time.monotonic()
            answer = b""
            while chunk := s.recv(4096):
                answer += chunk
            held = time.monotonic() - start
        print(f"\ntrickled body: answered and closed after {held:.1f} s")
        assert held < BODY_TIMEOUT_S + 5, f"held {held:.1f} s"
        assert answer.startswith(b"HTTP/1.1 408"), answer[:80]
        for _ in range(3):  # clients that go away mid-body
            with socket.create_connection((parts.hostname, parts.port), timeout=5) as s:
                s.sendall(head)
                time.sleep(0.2)
        time.sleep(0.5)
    finally:
        testbed.stop()
    # uvicorn's own loggers write to standard error without reaching the root logger: both are looked at.
    tracebacks = [r for r in caplog.records if r.exc_info or "Traceback" in r.getMessage()]
    assert not tracebacks, [r.getMessage() for r in tracebacks]
    err = capfd.readouterr().err
    assert "Traceback" not in err and "Exception in ASGI" not in err, err[-3000:]


def test_refused_websockets_closures_page_limits_and_forged_logouts_are_audited(tmp_path):
    """Before, the audit log had none of these: WebSockets refused for no or a bogus session, pages closed for
    their rate, size or a binary message, a page beyond the account's limit, a forged logout."""
    from moldosc.serve.web.clients import MAX_CLIENTS_PER_USER, MAX_MESSAGE_BYTES, MESSAGES_PER_S

    testbed = _own_view(tmp_path)
    try:
        url = testbed.web.url

        def closed(ws, send):
            send(ws)
            with pytest.raises(websockets.exceptions.ConnectionClosed):
                while True:
                    ws.recv(timeout=5)

        for cookie in (None, "moldosc_session=bogus"):
            with _ws(url, cookie) as ws:
                closed(ws, lambda ws: None)
        cookie = _session_cookie(url)
        with _ws(url, cookie) as ws:
            _until(ws, "hello")
            closed(ws, lambda ws: ws.send(b"\x00binary"))
        with _ws(url, cookie) as ws:
            _until(ws, "hello")
            closed(ws, lambda ws: [ws.send("{}") for _ in range(int(3 * MESSAGES_PER_S))])
        with _ws(url, cookie) as ws:
            _until(ws, "hello")
            closed(ws, lambda ws: ws.send(" " * (MAX_MESSAGE_BYTES - 10) + "{}" + " " * 20))
        with contextlib.ExitStack() as stack:
            for _ in range(MAX_CLIENTS_PER_USER):
                _until(stack.enter_context(_ws(url, cookie)), "hello")
            with _ws(url, cookie) as extra:
                closed(extra, lambda ws: None)
        body = urllib.parse.urlencode({"csrf": "forged"})
        _http(url, "POST", "/logout", body, {"content-type": "application/x-www-form-urlencoded", "cookie": cookie})
        time.sleep(0.3)
    finally:
        testbed.stop()
    audit = [json.loads(line) for line in (tmp_path / "certs" / "audit.jsonl").read_text().splitlines()]

    def has(event, result, words):
        return any(e["event"] == event and e["result"] == result and words in (e.get("detail") or "")
                   for e in audit)

    assert has("web websocket", "refused", "no session"), audit
    assert has("web websocket", "refused", "no live session")
    assert has("web websocket", "closed", "messages are JSON text")
    assert has("web websocket", "closed", "messages a second")
    assert has("web websocket", "closed", "a message longer than")
    assert has("web websocket", "refused", "pages open already")
    assert has("web logout", "refused", "CSRF")
