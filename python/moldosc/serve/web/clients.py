"""The web view's pages over WebSocket: what each is sent (frames at :data:`FRAME_HZ`), what it may ask.

A page says what it shows (window, width); it is sent a frame every :data:`FRAME_S`: the traces
decimated for its width, the status, and, when new, the spectra and ``t_N`` (once a second). Each page
has a bounded queue (:class:`~moldosc.serve.decimate.DroppingQueue`) between the frames made and those
sent: a page that reads slowly gets the newest frame and loses the rest, one that stops reading for
:data:`SEND_TIMEOUT_S` is disconnected, and neither holds up the others or the loop (the loop only fills
its tap, :class:`~moldosc.serve.web.sources.LiveSource`). An operator's page may change the inputs and
run the actions, each message carrying the session's CSRF token; a viewer's may not (refused, recorded).
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import math
import time

import numpy as np

from moldosc.errors import ConfigError
from moldosc.serve.controls import ACTIONS, ControlRefused
from moldosc.serve.controls import shown as shown_value
from moldosc.serve.decimate import DroppingQueue
from moldosc.serve.web.auth import WebLogin, WebSessions
from moldosc.serve.web.frames import ViewRequest, analysis_of, check_view, traces_of
from moldosc.serve.web.sources import LiveSource, Playback, Recording

__all__ = ["FRAME_HZ", "MAX_CLIENTS", "MAX_CLIENTS_PER_USER", "MAX_MESSAGE_BYTES", "ViewHub"]

log = logging.getLogger("moldosc.web")

#: Frames a page is sent per second.
FRAME_HZ = 25.0
FRAME_S = 1.0 / FRAME_HZ
#: The loop's tap is drained, and the status read, this often [s].
POLL_S, STATUS_S = 0.02, 0.1
#: Spectra, harmonics and t_N are recomputed this often [s].
ANALYSIS_S = 1.0
#: Pages connected at once (each costs the server a decimation per frame).
MAX_CLIENTS = 12
#: Frames waiting for a page that reads slowly; more and the oldest goes.
QUEUE_FRAMES = 2
#: A page that has not taken a frame for this long is disconnected [s].
SEND_TIMEOUT_S = 10.0
#: Largest message a page may send [bytes], and how many per second on average (burst twice that).
MAX_MESSAGE_BYTES = 4096
MESSAGES_PER_S = 20.0
#: WebSocket close codes: policy (4401: log in again; 1008 a violation; 1013 try later).
CLOSE_LOGIN, CLOSE_POLICY, CLOSE_BUSY, CLOSE_UNSUPPORTED = 4401, 1008, 1013, 1003
#: Pages one account (or one anonymous host) may have at once, so that a viewer cannot take every place.
MAX_CLIENTS_PER_USER = 4
#: Pages anonymous viewers may have at once, all hosts together (an account's page always finds a place).
MAX_ANONYMOUS_CLIENTS = 4


class ViewHub:
    """The one source of a web server and the pages connected to it."""

    def __init__(self, source: LiveSource | Recording, sessions: WebSessions):
        self.source = source
        self.sessions = sessions
        self.clients = 0
        #: Pages per session owner (an account, or an anonymous viewer's host).
        self.pages: collections.Counter[str] = collections.Counter()
        self.analysis: dict | None = None
        self.analysis_seq = 0
        self.status: dict = {}
        self.stopped = asyncio.Event()

    @property
    def live(self) -> bool:
        return isinstance(self.source, LiveSource)

    async def run(self) -> None:
        """Drain the loop's tap, refresh the status and the analysis (live only) until stopped."""
        if not isinstance(self.source, LiveSource):
            return
        source = self.source
        next_status = next_analysis = 0.0
        while not self.stopped.is_set():
            source.poll()
            now = time.monotonic()
            if now >= next_status:
                self.status = finite(source.status())
                next_status = now + STATUS_S
            if now >= next_analysis:
                signals = {k: v.copy() for k, v in source.history.signals().items()}
                f = source.frequency_hz(signals)
                self.analysis = finite(await asyncio.to_thread(analysis_of, signals, f or math.nan, source.plot))
                self.analysis_seq += 1
                next_analysis = now + ANALYSIS_S
            try:
                await asyncio.wait_for(self.stopped.wait(), POLL_S)
            except TimeoutError:
                pass

    def hello(self, login: WebLogin) -> dict:
        """The first message to a page: its role, what it may set, what the plot means."""
        plot = self.source.plot
        hello: dict = {"type": "hello", "mode": "live" if self.live else "replay", "role": login.role,
                       "user": login.user, "casting_speed": plot.casting_speed, "intended": plot.intended,
                       "lever": plot.lever, "frame_hz": FRAME_HZ}
        if isinstance(self.source, LiveSource):
            controls = self.source.controls
            values = controls.values()
            hello["inputs"] = [{"key": i.key, "name": i.name, "unit": i.unit, "low": i.low, "high": i.high,
                                "description": i.description, "value": values[i.key]}
                               for i in controls.inputs.values() if i.key != "u"]
            hello["actions"] = list(ACTIONS)
            hello["plant"] = self.source.session.plant.name
        else:
            hello["span"] = list(self.source.span)
            hello["plant"] = self.source.plant.name
            hello["file"] = self.source.path.name
            hello["summary_t_n_s"] = self.source.summary_t_n_s
        return hello

    async def serve(self, websocket, token: str, login: WebLogin, peer: str | None) -> None:
        """One page, from its accepted WebSocket to its end."""
        page = _Page(self, websocket, token, login, peer)
        self.clients += 1
        self.pages[login.owner] += 1
        try:
            await page.run()
        finally:
            self.clients -= 1
            self.pages[login.owner] -= 1

    def refusal(self, login: WebLogin) -> str | None:
        """Why one more page of ``login`` is not served now, or None."""
        if self.clients >= MAX_CLIENTS:
            return f"{MAX_CLIENTS} pages are connected already: try later"
        if login.user is None and sum(n for owner, n in self.pages.items() if owner.startswith("host ")) \
                >= MAX_ANONYMOUS_CLIENTS:
            return f"anonymous viewers have {MAX_ANONYMOUS_CLIENTS} pages open already: log in, or try later"
        if self.pages[login.owner] >= MAX_CLIENTS_PER_USER:
            return f"this account has {MAX_CLIENTS_PER_USER} pages open already: close one"
        return None


class _Page:
    def __init__(self, hub: ViewHub, websocket, token: str, login: WebLogin, peer: str | None):
        self.hub, self.ws, self.token, self.login, self.peer = hub, websocket, token, login, peer
        self.view = ViewRequest()
        self.frames: DroppingQueue[str] = DroppingQueue(QUEUE_FRAMES)
        self.replies: collections.deque[str] = collections.deque(maxlen=64)
        self.ready = asyncio.Event()
        self.playback = Playback(hub.source) if isinstance(hub.source, Recording) else None
        self.sent_analysis = -1
        self.next_analysis = 0.0
        self.seq = 0
        self.budget, self.budget_at = 2 * MESSAGES_PER_S, time.monotonic()

    async def run(self) -> None:
        await self.ws.send_text(json.dumps(self.hub.hello(self.login)))
        tasks = [asyncio.create_task(t) for t in (self._produce(), self._write(), self._read())]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in done:
                if task.exception() is not None and not isinstance(task.exception(), _Closed):
                    log.warning("web view: a page ended on %r", task.exception())
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    # -- out ------------------------------------------------------------------------------------
    async def _produce(self) -> None:
        tick = time.monotonic()
        while True:
            if self.hub.sessions.session(self.token) is None:
                await self._close(CLOSE_LOGIN, "the session ended: log in again")
                return
            self.frames.put(self._frame())
            self.ready.set()
            tick += FRAME_S
            delay = tick - time.monotonic()
            if delay < 0:  # fell behind (a busy machine): skip the frames missed, never make them in a burst
                tick, delay = time.monotonic(), 0.0
            await asyncio.sleep(delay)

    def _frame(self) -> str:
        self.seq += 1
        frame: dict = {"type": "frame", "seq": self.seq, "sent_ms": time.time() * 1e3}
        if self.playback is not None:
            self.playback.advance()
            signals = self.playback.signals()
            end = self.playback.head
            frame["status"] = finite(self.playback.status())
            if time.monotonic() >= self.next_analysis:
                f = self.playback.frequency_hz(signals)
                frame["analysis"] = finite(analysis_of(signals, f or math.nan, self.playback.plot))
                self.next_analysis = time.monotonic() + ANALYSIS_S
        else:
            source = self.hub.source
            assert isinstance(source, LiveSource)
            signals = source.history.signals()
            t = signals["time"]
            # Half a step past the newest sample: the next one lies outside the window, whatever the rounding.
            end = float(t[-1]) + 0.5 / source.rate_hz if t.size else self.view.window_s
            frame["status"] = self.hub.status
            if self.sent_analysis != self.hub.analysis_seq:
                frame["analysis"] = self.hub.analysis
                self.sent_analysis = self.hub.analysis_seq
        plot = self.hub.source.plot
        frame |= traces_of(signals, end, self.view, plot) if signals["time"].size else {
            "start": end - self.view.window_s, "end": end, "columns": self.view.columns, "traces": {}, "strips": []}
        frame["dropped_frames"] = self.frames.dropped
        return json.dumps(frame, allow_nan=False, default=_plain)

    async def _write(self) -> None:
        while True:
            await self.ready.wait()
            self.ready.clear()
            messages = [self.replies.popleft() for _ in range(len(self.replies))] + self.frames.take()[-1:]
            for text in messages:
                try:
                    await asyncio.wait_for(self.ws.send_text(text), SEND_TIMEOUT_S)
                except TimeoutError:
                    log.warning("web view: a page (%s) took no frame for %g s: disconnected", self.peer,
                                SEND_TIMEOUT_S)
                    raise _Closed() from None

    def _reply(self, message: dict) -> None:
        self.replies.append(json.dumps(message, allow_nan=False, default=_plain))
        self.ready.set()

    async def _close(self, code: int, reason: str) -> None:
        # Every closure the server decides is audited: who was cut off, and why.
        self.hub.sessions.record("websocket", "closed", user=self.login.user, peer=self.peer,
                                 detail=f"{code}: {reason}", throttle=reason)
        try:
            await self.ws.close(code=code, reason=reason[:120])
        except RuntimeError:
            pass  # already closed
        raise _Closed()

    # -- in -------------------------------------------------------------------------------------
    async def _read(self) -> None:
        from starlette.websockets import WebSocketDisconnect

        while True:
            try:
                received = await self.ws.receive()
            except (WebSocketDisconnect, RuntimeError):
                raise _Closed() from None
            if received["type"] == "websocket.disconnect":
                if received.get("code") == 1009:  # the server's WebSocket layer cut a message too long
                    self.hub.sessions.record("websocket", "closed", user=self.login.user, peer=self.peer,
                                             detail=f"1009: a message longer than {MAX_MESSAGE_BYTES} bytes")
                raise _Closed()
            text = received.get("text")
            if text is None:
                await self._close(CLOSE_UNSUPPORTED, "messages are JSON text")
            if not self._within_budget():
                await self._close(CLOSE_POLICY, f"more than {MESSAGES_PER_S:g} messages a second")
            if len(text.encode()) > MAX_MESSAGE_BYTES:
                await self._close(CLOSE_POLICY, f"a message longer than {MAX_MESSAGE_BYTES} bytes")
            try:
                message = json.loads(text)
            except (ValueError, RecursionError):
                message = None
            if not isinstance(message, dict):
                self._reply({"type": "result", "ok": False, "reason": "a message is a JSON object"})
                continue
            await self._handle(message)

    def _within_budget(self) -> bool:
        now = time.monotonic()
        self.budget = min(2 * MESSAGES_PER_S, self.budget + (now - self.budget_at) * MESSAGES_PER_S)
        self.budget_at = now
        self.budget -= 1
        return self.budget >= 0

    async def _handle(self, message: dict) -> None:
        kind, request = message.get("type"), message.get("id")
        if not (request is None or (isinstance(request, int) and not isinstance(request, bool))):
            request = None
        reply: dict[str, object] = {"type": "result", "id": request, "request": kind if isinstance(kind, str) else None}
        try:
            if kind == "view":
                self.view = check_view(message.get("window_s"), message.get("columns"))
                reply |= {"window_s": self.view.window_s, "columns": self.view.columns}
            elif kind in ("seek", "speed", "play", "pause"):
                self._replay(kind, message)
            elif kind in ("control", "action"):
                await self._control(kind, message)
            else:
                raise ConfigError(f"type = {str(kind)[:40]!r}: one of view, control, action, seek, speed, play, "
                                  "pause", key="type")
        except ConfigError as exc:
            self._reply(reply | {"ok": False, "reason": str(exc)})
            return
        self._reply(reply | {"ok": True})

    def _replay(self, kind: str, message: dict) -> None:
        if self.playback is None:
            raise ConfigError(f"{kind}: the live view follows the running loop (seek, speed, play and pause "
                              "are for a replay)", key="type")
        if kind == "seek":
            self.playback.seek(message.get("time"))
            self.next_analysis = 0.0
        elif kind == "speed":
            self.playback.set_speed(message.get("value"))
        else:
            self.playback.play(kind == "play")

    async def _control(self, kind: str, message: dict) -> None:
        name, value = message.get("name"), message.get("value")
        shown = f"{str(name)[:40]}" + ("" if kind == "action" else f" = {shown_value(value)}")
        user = self.login.user
        if not isinstance(self.hub.source, LiveSource):
            raise ConfigError(f"{kind} {shown}: a replay has no plant to change", key="type")
        if self.login.role != "operator":
            self.hub.sessions.record("control", "refused", user=user, peer=self.peer,
                                     detail=f"{shown}: needs the operator role")
            raise ConfigError(f"{shown}: the viewer role sees the plant and changes nothing (log in as an operator)",
                              key="role")
        if not self.login.checks(message.get("csrf")):
            self.hub.sessions.record("control", "refused", user=user, peer=self.peer,
                                     detail=f"{shown}: CSRF token missing or wrong")
            raise ConfigError("the request's CSRF token is missing or wrong: reload the page", key="csrf")
        controls = self.hub.source.controls
        if kind == "control" and (not isinstance(name, str) or name == "u" or name not in controls.inputs):
            offered = [k for k in controls.inputs if k != "u"]
            self.hub.sessions.record("control", "refused", user=user, peer=self.peer, detail=f"{shown}: no such input")
            raise ConfigError(f"input {str(name)[:40]!r}: the web view's inputs are " + (
                ", ".join(offered) if offered else "none (the external controller commands the valve over UDP or "
                "OPC UA)"), key="input")
        try:
            if kind == "action":
                if not isinstance(name, str):
                    raise ControlRefused(f"action {name!r}: one of {', '.join(ACTIONS)}", key="action")
                await asyncio.to_thread(controls.act, name)
            else:
                await asyncio.to_thread(controls.set, name, value)
        except ControlRefused as exc:
            self.hub.sessions.record("control", "refused", user=user, peer=self.peer, detail=str(exc))
            raise
        except (RuntimeError, ValueError) as exc:  # the loop refused (busy, stopped)
            raise ConfigError(f"{shown}: {' '.join(str(exc).split())}", key="control") from None
        self.hub.sessions.record("control", "accepted", user=user, peer=self.peer, detail=shown)


class _Closed(Exception):
    """The page is gone or was sent away."""


def finite(data):
    """``data`` with every NaN or infinity as None (JSON has neither)."""
    if isinstance(data, dict):
        return {k: finite(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [finite(v) for v in data]
    if isinstance(data, (float, np.floating)):
        return float(data) if math.isfinite(data) else None
    return data


def _plain(value):
    """JSON for NumPy scalars (the frames' numbers come from arrays)."""
    if isinstance(value, np.generic):
        value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            return None
        return value
    raise TypeError(f"{type(value).__name__} is not JSON")
