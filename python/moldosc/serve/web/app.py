"""The web view's HTTP side (Starlette): the login form, the page, its static files and the WebSocket.

Every response carries a Content-Security-Policy that allows this server's own scripts, styles and
WebSocket only (no inline script, no other origin, no framing), ``nosniff``, no referrer, and pages are
not cached. The login form carries a token of its own, matched against a cookie (a page of another site
cannot post a login into this one). A WebSocket opened from a page of another origin is refused before
it is accepted; one without a live session is closed with :data:`~moldosc.serve.web.clients.CLOSE_LOGIN`.
"""

from __future__ import annotations

import asyncio
import html
import secrets
import time
import urllib.parse
from importlib import resources

from moldosc.serve.web.auth import LoginRefused, WebSessions
from moldosc.serve.web.clients import CLOSE_BUSY, CLOSE_LOGIN, CLOSE_POLICY, ViewHub

__all__ = ["SECURITY_HEADERS", "build_app"]

#: The most a login form's body may hold [bytes].
MAX_FORM_BYTES = 4096
#: Seconds a form's body may take to arrive once its headers are in: a body that trickles (4000 bytes
#: declared, 9 sent) held its connection open for minutes.
BODY_TIMEOUT_S = 10.0

SECURITY_HEADERS = {
    "content-security-policy": "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
                               "connect-src 'self'; form-action 'self'; frame-ancestors 'none'; base-uri 'none'",
    "x-content-type-options": "nosniff",
    "referrer-policy": "no-referrer",
    "x-frame-options": "DENY",
    "cross-origin-opener-policy": "same-origin",
    "cross-origin-resource-policy": "same-origin",
}


def _template(name: str) -> str:
    return resources.files("moldosc.serve.web").joinpath("templates", name).read_text(encoding="utf-8")


#: The names a loopback server answers to: a request that names another host reached it through a name
#: that resolves to this machine without being it (DNS rebinding: another site's page talking to the view).
LOOPBACK_HOSTS = frozenset({"localhost", "127.0.0.1", "::1"})


def host_of(header: str) -> str:
    """The host of a ``Host`` header (``name``, ``name:port``, ``[v6]:port``), lower case, brackets dropped."""
    header = header.strip().lower()
    if header.startswith("["):
        return header[1:].partition("]")[0]
    name, colon, port = header.rpartition(":")
    return name if colon and port.isdigit() else header


def build_app(hub: ViewHub, sessions: WebSessions, https: bool, hosts: frozenset[str] | None = None):
    """The ASGI application of one web view; with ``hosts``, a request naming another host is refused."""
    from starlette.applications import Starlette
    from starlette.responses import HTMLResponse, PlainTextResponse, RedirectResponse, Response
    from starlette.routing import Mount, Route, WebSocketRoute
    from starlette.staticfiles import StaticFiles

    # Over HTTPS the cookies are Secure, with the __Host- prefix (only this host, path /, never plain HTTP).
    prefix = "__Host-" if https else ""
    session_cookie, login_cookie = f"{prefix}moldosc_session", f"{prefix}moldosc_login"
    index_page, login_page = _template("index.html"), _template("login.html")

    def cookie(response: Response, name: str, value: str, max_age: int | None = None) -> None:
        response.set_cookie(name, value, max_age=max_age, path="/", httponly=True, samesite="strict", secure=https)

    def page(text: str, status: int = 200) -> HTMLResponse:
        return HTMLResponse(text, status, headers={"cache-control": "no-store"})

    def peer(client) -> str | None:
        """``host:port`` of a request's or a socket's client (Starlette's address, or the scope's pair)."""
        return None if not client else f"{client[0]}:{client[1]}"

    def login_form(message: str = "", status: int = 200) -> HTMLResponse:
        token = secrets.token_urlsafe(24)
        response = page(login_page.replace("{{token}}", token).replace(
            "{{message}}", html.escape(message)).replace("{{anonymous}}", "" if sessions.allow_anonymous else
                                                        "hidden"), status)
        cookie(response, login_cookie, token, max_age=600)
        return response

    async def index(request):
        login = sessions.session(request.cookies.get(session_cookie))
        if login is None:
            return RedirectResponse("/login", 303)
        text = (index_page.replace("{{csrf}}", login.csrf).replace("{{role}}", login.role)
                .replace("{{user}}", html.escape(login.user or "anonymous")))
        return page(text)

    async def form_of(request) -> dict[str, str] | Response:
        """The fields of a posted form (each given once), or the response refusing it: a body of at most
        MAX_FORM_BYTES, its length declared, read no further than that."""
        length = request.headers.get("content-length")
        if length is None or not length.isdigit() or int(length) > MAX_FORM_BYTES:
            return PlainTextResponse(f"a form of at most {MAX_FORM_BYTES} bytes, with its length", 413)
        from starlette.requests import ClientDisconnect

        async def read() -> bytes | None:
            body = b""
            async for chunk in request.stream():
                body += chunk
                if len(body) > MAX_FORM_BYTES:
                    return None
            return body

        try:
            body = await asyncio.wait_for(read(), BODY_TIMEOUT_S)
        except TimeoutError:
            sessions.record("request", "refused", peer=peer(request.client),
                            detail=f"{request.url.path}: the body did not arrive within {BODY_TIMEOUT_S:g} s")
            return PlainTextResponse(f"the form did not arrive within {BODY_TIMEOUT_S:g} s", 408,
                                     headers={"connection": "close"})
        except ClientDisconnect:
            # The client went away mid-body: nobody to answer, and nothing wrong here (no traceback).
            return Response(status_code=400)
        if body is None:
            return PlainTextResponse(f"a form of at most {MAX_FORM_BYTES} bytes", 413)
        try:
            form = urllib.parse.parse_qs(body.decode("utf-8"), keep_blank_values=True, max_num_fields=8)
        except (UnicodeDecodeError, ValueError):
            return login_form("the form could not be read: try again", 400)
        return {k: v[0] for k, v in form.items() if len(v) == 1}

    async def login(request):
        if request.method == "GET":
            return login_form()
        field = await form_of(request)
        if isinstance(field, Response):
            return field
        expected, who = request.cookies.get(login_cookie), peer(request.client)
        if not expected or not secrets.compare_digest(field.get("token", "").encode(), expected.encode()):
            sessions.record("login", "refused", peer=who, detail="the form's token is missing or wrong")
            return login_form("the login form expired or came from elsewhere: log in again", 400)
        try:
            if field.get("anonymous") == "1":
                token, _ = sessions.anonymous(who)
            else:
                token, _ = await sessions.login_async(field.get("user", ""), field.get("password", ""), who)
        except LoginRefused as refusal:
            return login_form(refusal.reason, 429 if refusal.locked_s else 401)
        response = RedirectResponse("/", 303)
        cookie(response, session_cookie, token)
        response.delete_cookie(login_cookie, path="/", httponly=True, samesite="strict", secure=https)
        return response

    async def logout(request):
        token = request.cookies.get(session_cookie)
        login = sessions.session(token)
        field = await form_of(request)
        if isinstance(field, Response):
            return field
        if login is None or not login.checks(field.get("csrf")):
            # Another site's form (or a stale page) logs nobody out.
            why = "no live session" if login is None else "the CSRF token is missing or wrong"
            sessions.record("logout", "refused", user=None if login is None else login.user,
                            peer=peer(request.client), detail=why, throttle=why)
            return RedirectResponse("/", 303)
        sessions.record("logout", "accepted", user=login.user, peer=peer(request.client))
        sessions.logout(token)
        response = RedirectResponse("/login", 303)
        response.delete_cookie(session_cookie, path="/", httponly=True, samesite="strict", secure=https)
        return response

    async def websocket(ws):
        origin = ws.headers.get("origin")
        host = ws.headers.get("host")
        if origin is not None and urllib.parse.urlsplit(origin).netloc.lower() != (host or "").lower():
            sessions.record("websocket", "refused", peer=peer(ws.client),
                            detail=f"from another origin ({origin[:80]})")
            await ws.close(code=CLOSE_POLICY)
            return
        token = ws.cookies.get(session_cookie)
        login = sessions.session(token)
        await ws.accept()
        if login is None or token is None:
            why = "no session" if token is None else "no live session for its cookie"
            sessions.record("websocket", "refused", peer=peer(ws.client), detail=why, throttle=why)
            await ws.close(code=CLOSE_LOGIN, reason="log in first")
            return
        busy = hub.refusal(login)
        if busy is not None:
            sessions.record("websocket", "refused", user=login.user, peer=peer(ws.client), detail=busy,
                            throttle="busy")
            await ws.close(code=CLOSE_BUSY, reason=busy)
            return
        await hub.serve(ws, token, login, peer(ws.client))

    static = StaticFiles(directory=str(resources.files("moldosc.serve.web").joinpath("static")))
    app = Starlette(routes=[
        Route("/", index), Route("/login", login, methods=["GET", "POST"]), Route("/logout", logout, methods=["POST"]),
        WebSocketRoute("/ws", websocket), Mount("/static", static),
        # Browsers ask for an icon unprompted: answered, so that a 404 in the log means something.
        Route("/favicon.ico", lambda request: Response(status_code=204)),
    ])

    audited = [0.0]  # when a refused Host was last audited (a page of another site may send thousands)

    async def secured(scope, receive, send):
        if hosts is not None and scope["type"] in ("http", "websocket"):
            named = dict(scope.get("headers") or []).get(b"host", b"").decode("latin-1")
            if host_of(named) not in hosts and time.monotonic() - audited[0] >= 1.0:
                audited[0] = time.monotonic()
                sessions.record("request", "refused", peer=peer(scope.get("client")),
                                detail=f"Host {named[:80]!r} is not this server's (audited once a second at most)")
            if host_of(named) not in hosts:
                if scope["type"] == "websocket":
                    await send({"type": "websocket.close", "code": CLOSE_POLICY})
                else:
                    await PlainTextResponse("this server answers to its own address only (127.0.0.1, localhost, "
                                            "[::1])", 421)(scope, receive, send)
                return

        async def with_headers(message):
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                headers += [(k.encode(), v.encode()) for k, v in SECURITY_HEADERS.items()]
                if https:
                    headers.append((b"strict-transport-security", b"max-age=31536000"))
                message = message | {"headers": headers}
            await send(message)
        await app(scope, receive, with_headers)

    return secured
