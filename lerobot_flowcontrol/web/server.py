"""``SteeringPage``: the live steering page's server (aiohttp, HTTP and websockets in one thread).

The control loop (``lerobot-flowcontrol play``, or a runner through the ``browser`` key source)
stays synchronous: it reads :meth:`SteeringPage.held_keys` each tick, drains
:meth:`SteeringPage.take_commands`, and hands over camera frames and a status dict with
:meth:`SteeringPage.publish`; the page's sockets live on an asyncio loop in a daemon thread.

Why aiohttp: one well-kept package (already in LeRobot's dependency tree through its hub and
dataset stack) gives the HTTP server, websockets and a small static handler, with no ASGI server
to run beside it and no build step for the page.

Safety:

- It binds 127.0.0.1 by default. Any other bind address (anything but exactly ``127.0.0.1`` and
  ``::1``) needs the random token printed at start, as ``?token=`` in the URL: a request without
  it gets 403 (no page, no frames, no keys).
- One controller at a time: the first page controls, later ones are read-only (and told so); when
  the controller leaves, the longest-connected viewer takes over.
- Dead man: when the controlling page disconnects, hides or blurs (it says so), or sends no
  heartbeat for ``deadman_s`` (0.5 s), every key is released. No key stays held by a lost page.
- A malformed or oversized message is dropped with a log line and the connection kept; a flood
  is rate-limited (a token bucket per connection, excess dropped, logged once a second).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import io
import json
import logging
import math
import secrets
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from lerobot_flowcontrol.core.errors import FlowControlRuntimeError, InvalidInputError

log = logging.getLogger(__name__)

LOOPBACK = ("127.0.0.1", "::1")
MODES = ("play", "source")
MAX_MESSAGE_BYTES = 1024
#: KeyboardEvent.code -> the key names of the key maps (``teleop.keymaps``).
CODE_NAMES = {
    "ArrowUp": "up_arrow",
    "ArrowDown": "down_arrow",
    "ArrowLeft": "left_arrow",
    "ArrowRight": "right_arrow",
    "ShiftLeft": "shift",
    "ShiftRight": "shift_r",
    "ControlLeft": "ctrl_l",
    "ControlRight": "ctrl_r",
    "Space": "space",
    **{f"Key{c}": c.lower() for c in "ABCDEFGHIJKLMNOPQRSTUVWXYZ"},
}
#: Keys that are page commands in ``play`` mode (the runner owns episodes in ``source`` mode).
PLAY_COMMANDS = {"r": "reset", "space": "pause"}
SETTINGS = ("tau", "perturb_steps", "mode", "speed", "key_frame")


KEY_LABELS = {
    "up_arrow": "↑",
    "down_arrow": "↓",
    "left_arrow": "←",
    "right_arrow": "→",
    "shift_r": "right shift",
    "shift": "left shift",
    "ctrl_r": "right ctrl",
    "ctrl_l": "left ctrl",
}
COMMAND_ROWS = (
    (("left", "right"), "left (+y) / right (−y)"),
    (("forward", "backward"), "forward (+x) / backward (−x)"),
    (("up", "down"), "up (+z) / down (−z)"),
    (("gripper_close", "gripper_open"), "close / open the gripper"),
)


def keymap_rows(keymap: Mapping[str, str], mode: str) -> str:
    """The page's key table for a key map (``teleop.keymaps``) and mode, as HTML rows."""
    import html

    def keys_for(command):
        return " or ".join(KEY_LABELS.get(k, k) for k, c in keymap.items() if c == command) or "-"

    rows = [(f"{keys_for(a)} / {keys_for(b)}", what) for (a, b), what in COMMAND_ROWS]
    if mode == "play":
        rows += [("r", "a new seeded episode"), ("space", "pause / go on")]
    else:
        rows.append(
            (
                f"{keys_for('mark_success')} / {keys_for('mark_failure')}",
                "mark the episode a success / failure",
            )
        )
    return "\n".join(f"        <tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>" for k, v in rows)


class PortInUseError(FlowControlRuntimeError):
    """The page's port is taken; the message names the port and the flag that sets it."""


@dataclass
class _Client:
    ws: object
    since: float
    controller: bool = False
    last_heartbeat: float = 0.0
    tokens: float = 0.0
    last_refill: float = 0.0
    last_drop_log: dict = field(default_factory=dict)  # kind of drop -> when it was last logged
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    sent_frames: int = -1


class SteeringPage:
    """The page and its sockets. ``mode``: ``play`` (the page also restarts / pauses episodes and
    changes the steering settings) or ``source`` (keys only; ``y`` / ``n`` are marks).

    Args:
        host, port: where to bind; ``port=0`` takes a free one (:attr:`port` then says which).
        flag: the option that sets the port, named in the port-in-use error.
        deadman_s: heartbeat timeout of the controlling page.
        rate: messages per second a page may send (twice that in a burst).
        max_fps: the most camera frames per second sent to the pages.
        jpeg_quality: the frames' JPEG quality.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8765,
        *,
        mode: str = "play",
        flag: str = "--port",
        deadman_s: float = 0.5,
        rate: float = 60.0,
        max_fps: float = 30.0,
        jpeg_quality: int = 80,
        title: str = "flow control",
        keymap: Mapping[str, str] | None = None,
    ) -> None:
        if mode not in MODES:
            raise InvalidInputError(f"mode must be one of {MODES}, got {mode!r}")
        if not 0 <= int(port) <= 65535:
            raise InvalidInputError(f"{flag}: a port is 0..65535, got {port}")
        self.host, self.port, self.mode, self.flag = host, int(port), mode, flag
        self.deadman_s, self.rate, self.max_fps, self.jpeg_quality = deadman_s, rate, max_fps, jpeg_quality
        self.title = title
        self.keymap = dict(keymap) if keymap is not None else None
        self.token = None if host in LOOPBACK else secrets.token_urlsafe(16)
        self._lock = threading.Lock()
        self._held: set[str] = set()
        self._commands: list[dict] = []
        self._settings: dict = {}
        self._status: dict = {}
        self._raw_frames: list[np.ndarray] = []
        self._frame_seq = 0
        self._encoded: tuple[int, list[tuple[int, bytes]]] = (0, [])  # (frame seq, JPEGs)
        self._encode_lock: asyncio.Lock | None = None
        self._last_frame_t = 0.0
        self._clients: list[_Client] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._runner = None
        self._stop: asyncio.Event | None = None
        self._keydown_ms: float | None = None  # the page's clock at the last key press (the benchmark's)
        self.dropped = 0

    # -- the control loop's side ----------------------------------------------------------------
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        query = f"/?token={self.token}" if self.token else "/"
        return f"http://{host}:{self.port}{query}"

    def held_keys(self) -> set[str]:
        """The keys held on the controlling page; none once the server has stopped (or died)."""
        if self._thread is None or not self._thread.is_alive():
            return set()
        with self._lock:
            return set(self._held)

    def take_keydown(self) -> float | None:
        """The page's clock (ms) at the last key press not yet taken, or None."""
        with self._lock:
            t, self._keydown_ms = self._keydown_ms, None
        return t

    def clear_keydown(self) -> None:
        with self._lock:
            self._keydown_ms = None

    def take_commands(self) -> list[dict]:
        """Page commands since the last call (``play`` mode): ``{"command": "reset" | "pause"}`` and
        ``{"command": "settings", ...}``."""
        with self._lock:
            out, self._commands = self._commands, []
        return out

    def publish(self, status: Mapping | None = None, frames: Mapping[str, np.ndarray] | None = None) -> None:
        """Hand the pages a status dict and camera frames (HxWx3 uint8, by camera name), at most
        ``max_fps`` frames a second and only while a page is connected. The frames are copied here
        and JPEG-encoded on the server's thread, once each, not in the caller's control loop."""
        raw = None
        now = time.monotonic()
        if frames and self._clients and now - self._last_frame_t >= 1.0 / self.max_fps:
            self._last_frame_t = now
            raw = [np.array(img, dtype=np.uint8, copy=True) for img in frames.values()]
            names = list(frames)
        with self._lock:
            if status is not None:
                self._status = dict(status)
            if raw is not None:
                self._raw_frames = raw
                self._frame_seq += 1
                self._status["cameras"] = names
        loop = self._loop
        if loop is not None and (status is not None or raw is not None):
            with contextlib.suppress(RuntimeError):  # the server is stopping
                loop.call_soon_threadsafe(self._wake_all)

    def _jpeg(self, img: np.ndarray) -> bytes:
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(img, dtype=np.uint8)).save(
            buf, format="JPEG", quality=self.jpeg_quality
        )
        return buf.getvalue()

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> SteeringPage:
        """Bind and serve in a daemon thread; raises :class:`PortInUseError` when the port is taken."""
        ready = threading.Event()
        failure: list[BaseException] = []

        def run():
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._serve(ready))
            except BaseException as e:  # reported to start() if it happened while binding
                failure.append(e)
                ready.set()
            finally:
                self._loop = None  # publish() after this is a no-op, not an error
                loop.close()

        self._thread = threading.Thread(target=run, name="flowcontrol-page", daemon=True)
        self._thread.start()
        if not ready.wait(30):
            raise FlowControlRuntimeError(
                f"the steering page did not start on {self.host}:{self.port} in 30 s"
            )
        if failure:
            e = failure[0]
            if isinstance(e, OSError) and e.errno in (errno.EADDRINUSE, errno.EACCES):
                raise PortInUseError(
                    f"port {self.port} on {self.host} is in use (or not allowed): pass another one with "
                    f"{self.flag} (0 picks a free port)"
                ) from None
            if isinstance(e, OSError) and e.errno == errno.EADDRNOTAVAIL:
                raise FlowControlRuntimeError(
                    f"{self.host} is not an address of this machine: bind 127.0.0.1 (the default) or one of its own"
                ) from None
            raise FlowControlRuntimeError(
                f"the steering page could not start on {self.host}:{self.port}: {e}"
            )
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(10)
        self._thread = None

    def __enter__(self) -> SteeringPage:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- the server -----------------------------------------------------------------------------
    async def _serve(self, ready: threading.Event) -> None:
        from aiohttp import web

        self._stop = asyncio.Event()
        self._encode_lock = asyncio.Lock()
        app = web.Application(middlewares=[self._token_middleware()])
        app.router.add_get("/", self._index)
        app.router.add_get("/page.js", self._static("page.js", "text/javascript"))
        app.router.add_get("/page.css", self._static("page.css", "text/css"))
        app.router.add_get("/ws", self._websocket)
        app.router.add_get("/favicon.ico", _no_content)
        runner = web.AppRunner(app, access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, self.host, self.port, reuse_address=False)
        await site.start()
        if self.port == 0:
            self.port = runner.addresses[0][1]
        ready.set()
        watchdog = asyncio.ensure_future(self._deadman())
        try:
            await self._stop.wait()
        finally:
            watchdog.cancel()
            for c in list(self._clients):
                with contextlib.suppress(Exception):
                    await c.ws.close()
            await runner.cleanup()

    def _authorized(self, request) -> bool:
        if self.token is None:
            return True
        given = request.query.get("token", "").encode("utf-8", "replace")
        return secrets.compare_digest(given, self.token.encode())

    def _same_origin(self, request) -> bool:
        """A page on another site may open a websocket to this machine (browsers apply no CORS to
        websockets), and a rebound DNS name may fetch the page: on loopback, only this server's own
        page, at one of its own addresses, gets in (off loopback the token decides)."""
        if self.host not in LOOPBACK:
            return True
        host = request.host or ""
        if host not in {f"{h}:{self.port}" for h in ("127.0.0.1", "localhost", "[::1]")}:
            return False
        origin = request.headers.get("Origin")
        return origin is None or origin == f"{request.scheme}://{host}"

    def _token_middleware(self):
        from aiohttp import web

        @web.middleware
        async def middleware(request, handler):
            if request.path == "/favicon.ico":
                return await handler(request)
            if not self._authorized(request):
                log.warning(f"steering page: refused {request.method} {request.path} without the token")
                raise web.HTTPForbidden(text="403: this page needs the token printed at start (?token=...)")
            if not self._same_origin(request):
                log.warning(
                    f"steering page: refused {request.path} from Host {request.host!r}, Origin "
                    f"{request.headers.get('Origin')!r} (not this server's own page)"
                )
                raise web.HTTPForbidden(text="403: only the page this server serves may connect")
            return await handler(request)

        return middleware

    async def _index(self, request):
        from aiohttp import web

        html = resources.files(__package__).joinpath("page", "index.html").read_text()
        query = f"?token={self.token}" if self.token else ""
        from lerobot_flowcontrol.teleop.keymaps import get_keymap

        rows = keymap_rows(self.keymap if self.keymap is not None else get_keymap("arrows"), self.mode)
        html = (
            html.replace("{{TITLE}}", self.title).replace("{{MODE}}", self.mode).replace("{{QUERY}}", query)
        )
        html = html.replace("{{KEYROWS}}", rows)
        return web.Response(text=html, content_type="text/html", headers={"Cache-Control": "no-store"})

    def _static(self, name: str, content_type: str):
        from aiohttp import web

        async def handler(request):
            body = resources.files(__package__).joinpath("page", name).read_text()
            return web.Response(text=body, content_type=content_type, headers={"Cache-Control": "no-store"})

        return handler

    async def _websocket(self, request):
        from aiohttp import WSMsgType, web

        ws = web.WebSocketResponse(heartbeat=None, max_msg_size=64 * 1024)
        await ws.prepare(request)
        now = time.monotonic()
        client = _Client(ws, since=now, last_heartbeat=now, tokens=2 * self.rate, last_refill=now)
        self._clients.append(client)
        self._assign_controller()
        sender = asyncio.ensure_future(self._sender(client))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    self._on_message(client, msg.data)
                elif msg.type == WSMsgType.BINARY:
                    self._drop(client, "a binary message")
                elif msg.type == WSMsgType.ERROR:
                    break
        finally:
            sender.cancel()
            self._clients.remove(client)
            if client.controller:
                self._release_all("the controlling page disconnected")
                self._assign_controller()
        return ws

    def _assign_controller(self) -> None:
        if self._clients and not any(c.controller for c in self._clients):
            first = min(self._clients, key=lambda c: c.since)
            first.controller = True
            first.last_heartbeat = time.monotonic()
        for c in self._clients:
            c.wake.set()

    def _drop(self, client: _Client, what: str, kind: str | None = None) -> None:
        """Count and log a dropped message, each kind at most once a second (a flood logs little)."""
        self.dropped += 1
        now = time.monotonic()
        kind = kind or what
        if now - client.last_drop_log.get(kind, -1.0) >= 1.0:
            client.last_drop_log[kind] = now
            log.warning(f"steering page: dropped {what} (the connection stays open)")

    def _on_message(self, client: _Client, data: str) -> None:
        now = time.monotonic()
        if len(data) > MAX_MESSAGE_BYTES:
            self._drop(client, f"an oversized message ({len(data)} bytes > {MAX_MESSAGE_BYTES})", "oversized")
            return
        try:
            msg = json.loads(data, parse_constant=_no_constant)
            kind = msg["type"]
        except (ValueError, KeyError, TypeError):
            self._drop(client, "a malformed message")
            return
        client.tokens = min(2 * self.rate, client.tokens + (now - client.last_refill) * self.rate)
        client.last_refill = now
        releasing = kind == "release" or (kind == "key" and msg.get("down") is False)
        if client.tokens < 1.0 and not releasing:  # a release always goes through: no key stays held
            self._drop(client, "a message over the rate limit")
            return
        client.tokens = max(0.0, client.tokens - 1.0)
        if not client.controller:
            return  # read-only pages send heartbeats only; nothing they send acts
        if kind == "hb":
            client.last_heartbeat = now
        elif kind == "key":
            self._on_key(client, msg)
        elif kind == "release":
            self._release_all(f"the controlling page {msg.get('why', 'let go')}")
        elif kind == "settings" and self.mode == "play":
            values = {k: msg[k] for k in SETTINGS if k in msg}
            if values:
                with self._lock:
                    self._commands.append({"command": "settings", **values})
        else:
            self._drop(client, f"an unknown message type {str(kind)[:20]!r}", "type")

    def _on_key(self, client: _Client, msg: dict) -> None:
        code = msg.get("code")
        name = CODE_NAMES.get(code) if isinstance(code, str) else None
        down = msg.get("down")
        if name is None or not isinstance(down, bool):
            self._drop(client, f"a key message with no known code ({str(msg.get('code'))[:20]!r})", "key")
            return
        client.last_heartbeat = time.monotonic()
        if name in PLAY_COMMANDS:
            if self.mode == "play" and down:
                with self._lock:
                    self._commands.append({"command": PLAY_COMMANDS[name]})
            return
        with self._lock:
            if down:
                self._held.add(name)
                t = msg.get("t")
                if isinstance(t, (int, float)) and math.isfinite(t):
                    self._keydown_ms = float(t)
            else:
                self._held.discard(name)
        for c in self._clients:
            c.wake.set()

    def _release_all(self, why: str) -> None:
        with self._lock:
            had, self._held = self._held, set()
        if had:
            log.info(f"steering page: released {sorted(had)}: {why}")

    async def _deadman(self) -> None:
        interval = 0.05
        last = time.monotonic()
        skipped = False
        while True:
            await asyncio.sleep(interval)
            now = time.monotonic()
            stalled = now - last > 4 * interval and not skipped
            last, skipped = now, stalled
            if stalled:
                # This loop was starved (the control loop held the interpreter): heartbeats that
                # arrived meanwhile are still unread. Read them (one round) before judging the page.
                continue
            for c in self._clients:
                if c.controller and now - c.last_heartbeat > self.deadman_s and self._held:
                    self._release_all(f"sent no heartbeat for {self.deadman_s:g} s")

    def _wake_all(self) -> None:
        for c in self._clients:
            c.wake.set()

    async def _jpegs(self, seq: int) -> list[tuple[int, bytes]]:
        """The newest frames as JPEGs, encoded once (in a worker thread) whichever page asks first."""
        async with self._encode_lock:
            if self._encoded[0] != seq:
                with self._lock:
                    raw, seq = self._raw_frames, self._frame_seq
                jpegs = await asyncio.get_running_loop().run_in_executor(
                    None, lambda: [(i, self._jpeg(img)) for i, img in enumerate(raw)]
                )
                self._encoded = (seq, jpegs)
            return self._encoded[1]

    async def _sender(self, client: _Client) -> None:
        """Sends each page the newest status and frames only: a slow page skips frames, never
        queues them."""
        try:
            while not client.ws.closed:
                await client.wake.wait()
                client.wake.clear()
                with self._lock:
                    frame_seq = self._frame_seq
                    status = dict(self._status)
                    held = sorted(self._held)
                frames = await self._jpegs(frame_seq) if frame_seq != client.sent_frames else []
                page = {
                    "type": "status",
                    "role": "controller" if client.controller else "viewer",
                    "mode": self.mode,
                    "held": held,
                    **status,
                }
                await client.ws.send_str(json.dumps(page, default=_jsonable))
                for i, jpeg in frames:
                    await client.ws.send_bytes(bytes([i]) + jpeg)
                client.sent_frames = frame_seq
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            return


async def _no_content(request):
    from aiohttp import web

    return web.Response(status=204)


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number a page may send")


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)
