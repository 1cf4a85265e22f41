"""Who is logged in to the web view, with which role, and the tokens that prove it.

The accounts are the OPC UA server's (:mod:`moldosc.serve.users`: a viewer sees, an operator also
controls), refused logins lock a user name and a peer out as there (:class:`~moldosc.serve.logins.LoginGuard`),
and every login, refusal and control goes to the same audit log. A login gives a session: a random token
in a cookie the page's scripts cannot read (HttpOnly, SameSite=Strict, Secure over HTTPS), and a second
random token, the CSRF token, that the page sends with every control; a request from another site carries
the cookie at most, never the CSRF token. Sessions end after :data:`IDLE_S` without use or
:data:`LIFETIME_S` after the login; an account keeps at most :data:`SESSIONS_PER_USER` (its oldest goes),
the server :data:`MAX_SESSIONS` (a login beyond is refused).
"""

from __future__ import annotations

import dataclasses
import hmac
import secrets
import threading
import time

from moldosc.serve.logins import AuditLog, LoginBusy, LoginGuard, key_derivations, peer_host
from moldosc.serve.users import Account, unknown_account

__all__ = ["IDLE_S", "LIFETIME_S", "MAX_SESSIONS", "SESSIONS_PER_USER", "LoginRefused", "WebLogin", "WebSessions"]

#: A session unused this long ends [s] (a control room's screen keeps it alive: the page talks every second).
IDLE_S = 30 * 60.0
#: A session ends this long after its login, used or not [s].
LIFETIME_S = 12 * 3600.0
#: Sessions kept at once (a login beyond is refused), and per account or anonymous host (a login beyond ends
#: that account's oldest): nobody's logins can end another's session.
MAX_SESSIONS, SESSIONS_PER_USER = 256, 16
#: Anonymous sessions kept at once, apart from the accounts' (the oldest goes): however many addresses
#: anonymous visitors come from, an account's login is never refused for them.
MAX_ANONYMOUS_SESSIONS = 64
#: Longest user name and password read from the form (a longer one is refused before any key derivation).
MAX_FIELD = 256


class LoginRefused(Exception):
    """A login refused: ``reason`` for the page (never which of name and password was wrong)."""

    def __init__(self, reason: str, locked_s: float = 0.0):
        super().__init__(reason)
        self.reason = reason
        self.locked_s = locked_s


@dataclasses.dataclass
class WebLogin:
    user: str | None
    role: str
    csrf: str
    created: float
    used: float
    #: Whose session it is: the account, or an anonymous viewer's host.
    owner: str = ""

    def checks(self, token: object) -> bool:
        """Whether ``token`` is this session's CSRF token (compared in constant time)."""
        return isinstance(token, str) and token.isascii() and hmac.compare_digest(token, self.csrf)


class WebSessions:
    """Logins and their sessions for one web server."""

    def __init__(self, users: dict[str, Account], audit: AuditLog | None, allow_anonymous: bool = False,
                 clock=time.monotonic):
        self.users = users
        self.audit = audit
        self.allow_anonymous = allow_anonymous
        self.guard = LoginGuard()
        self.refused_logins = 0
        self._clock = clock
        self._sessions: dict[str, WebLogin] = {}
        self._lock = threading.Lock()

    def record(self, event: str, result: str, *, user: str | None = None, peer: str | None = None,
               detail: str | None = None, throttle: str | None = None) -> None:
        if self.audit is not None:
            self.audit.record(f"web {event}", result, user=user, peer=peer, detail=detail, throttle=throttle)

    def login(self, user: str, password: str, peer: str | None) -> tuple[str, WebLogin]:
        """A new session for ``user``, or :class:`LoginRefused`; either way recorded. The password is checked
        on the calling thread: the server awaits :meth:`login_async` instead."""
        now = self._clock()
        self._may_try(user, password, peer, now)
        return self._concluded(user, peer, now, self._check(user, password)())

    async def login_async(self, user: str, password: str, peer: str | None) -> tuple[str, WebLogin]:
        """:meth:`login` with the password checked on the bounded pool (:func:`~moldosc.serve.logins.
        key_derivations`): the event loop serves the pages meanwhile; a full pool refuses at once."""
        now = self._clock()
        self._may_try(user, password, peer, now)
        try:
            verified = await key_derivations().run(self._check(user, password))
        except LoginBusy as busy:
            self.record("login", "refused", user=user, peer=peer, detail=f"busy: {busy}", throttle="busy")
            self.refused_logins += 1
            raise LoginRefused("the server is busy checking other logins: try again in a few seconds", 5.0) from None
        return self._concluded(user, peer, self._clock(), verified)

    def _check(self, user: str, password: str):
        account = self.users.get(user)
        # The same key derivation for an unknown name: its answer takes as long as a wrong password's.
        return lambda: (account or unknown_account()).verifies(password) and account is not None

    def _may_try(self, user: str, password: str, peer: str | None, now: float) -> None:
        if not user or len(user) > MAX_FIELD or len(password) > MAX_FIELD:
            self._refuse(user[:MAX_FIELD] or None, peer, now, "malformed user name or password")
        wait = self.guard.locked_for(user, peer, now)
        if wait > 0:
            self.record("login", "locked out", user=user, peer=peer, detail=f"{wait:.0f} s more")
            self.refused_logins += 1
            self.guard.refused(user, peer, now, while_locked=True)
            raise LoginRefused(f"too many refused logins: try again in {wait:.0f} s", wait)

    def _concluded(self, user: str, peer: str | None, now: float, verified: bool) -> tuple[str, WebLogin]:
        account = self.users.get(user)
        if not verified or account is None:  # (an account removed while its password was checked: refused)
            self._refuse(user, peer, now, "wrong user name or password")
        assert account is not None
        self.guard.succeeded(user, peer)
        self.record("login", "accepted", user=user, peer=peer, detail=account.role)
        return self._open(user, account.role, now, f"user {user}")

    def anonymous(self, peer: str | None) -> tuple[str, WebLogin]:
        """A viewer's session without a login (only with ``allow_anonymous``)."""
        if not self.allow_anonymous:
            raise LoginRefused("log in: anonymous viewers are not allowed")
        self.record("login", "accepted", peer=peer, detail="anonymous, viewer")
        return self._open(None, "viewer", self._clock(), f"host {peer_host(peer or '')}")

    def _refuse(self, user: str | None, peer: str | None, now: float, why: str) -> None:
        self.record("login", "refused", user=user, peer=peer, detail=why)
        self.refused_logins += 1
        self.guard.refused(user, peer, now)
        raise LoginRefused("wrong user name or password")

    def _open(self, user: str | None, role: str, now: float, owner: str) -> tuple[str, WebLogin]:
        token = secrets.token_urlsafe(32)
        login = WebLogin(user, role, secrets.token_urlsafe(32), now, now, owner)
        with self._lock:
            self._expire(now)
            own = [t for t, s in self._sessions.items() if s.owner == owner]
            for old in own[:max(0, len(own) - SESSIONS_PER_USER + 1)]:
                del self._sessions[old]
            anonymous = [t for t, s in self._sessions.items() if s.user is None]
            if user is None:
                for old in anonymous[:max(0, len(anonymous) - MAX_ANONYMOUS_SESSIONS + 1)]:
                    del self._sessions[old]
            elif len(self._sessions) - len(anonymous) >= MAX_SESSIONS:
                raise LoginRefused(f"{MAX_SESSIONS} sessions are open on this server: try later")
            self._sessions[token] = login
        return token, login

    def session(self, token: str | None) -> WebLogin | None:
        """The live session of a cookie's token (its use noted), else None. A session whose account is gone
        or changed role since the server started ends."""
        if not token:
            return None
        now = self._clock()
        with self._lock:
            self._expire(now)
            login = self._sessions.get(token)
            if login is None:
                return None
            if login.user is not None and (self.users.get(login.user) is None
                                           or self.users[login.user].role != login.role):
                del self._sessions[token]
                return None
            login.used = now
            return login

    def logout(self, token: str | None) -> None:
        with self._lock:
            self._sessions.pop(token or "", None)

    def _expire(self, now: float) -> None:
        gone = [t for t, s in self._sessions.items() if now - s.used > IDLE_S or now - s.created > LIFETIME_S]
        for t in gone:
            del self._sessions[t]
