"""The steering page's server through real sockets (aiohttp's client): the token off loopback, one
controller, the dead man, malformed / oversized / flooding messages, a port in use. The page
itself in a real browser: tests/e2e/test_play_page.py."""

from __future__ import annotations

import asyncio
import json
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from lerobot_flowcontrol.web.key_source import BrowserKeySource, parse_browser_spec
from lerobot_flowcontrol.web.server import PortInUseError, SteeringPage


async def _session(url, coro):
    import aiohttp

    async with aiohttp.ClientSession() as http:
        return await coro(http, url)


def _run(url, coro):
    return asyncio.run(_session(url, coro))


def _ws_url(page: SteeringPage, token: str | None = None) -> str:
    q = f"?token={token}" if token else ""
    host = f"[{page.host}]" if ":" in page.host else page.host
    return f"ws://{host}:{page.port}/ws{q}"


async def _first_status(ws) -> dict:
    while True:
        msg = await ws.receive(timeout=5)
        if msg.type.name == "TEXT":
            return json.loads(msg.data)


def test_loopback_needs_no_token_and_other_binds_do():
    with SteeringPage("127.0.0.1", 0) as page:
        assert page.token is None
        assert urllib.request.urlopen(page.url, timeout=5).status == 200
    with SteeringPage("127.0.0.2", 0) as page:  # loopback, but not exactly 127.0.0.1: the token
        assert page.token and page.url.endswith(f"?token={page.token}")
        base = f"http://127.0.0.2:{page.port}"
        for path in ("/", "/page.js", "/ws", f"/?token={'x' * len(page.token)}"):
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(base + path, timeout=5)
            assert e.value.code == 403
        assert urllib.request.urlopen(page.url, timeout=5).status == 200

        async def no_token(http, url):
            import aiohttp

            with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                await http.ws_connect(url)
            return e.value.status

        assert _run(_ws_url(page), no_token) == 403
        assert page.held_keys() == set()


def test_one_controller_and_read_only_viewers():
    with SteeringPage("127.0.0.1", 0) as page:
        page.publish({"episode": 0})

        async def two_pages(http, url):
            a = await http.ws_connect(url)
            sa = await _first_status(a)
            b = await http.ws_connect(url)
            sb = await _first_status(b)
            await b.send_str(json.dumps({"type": "key", "code": "ArrowLeft", "down": True}))
            await asyncio.sleep(0.2)
            viewer_pressed = page.held_keys()
            await a.send_str(json.dumps({"type": "key", "code": "ArrowLeft", "down": True}))
            await asyncio.sleep(0.1)
            controller_pressed = page.held_keys()
            await a.close()  # the controller leaves: its keys go, the viewer takes over
            await asyncio.sleep(0.2)
            after = page.held_keys()
            sb2 = await _first_status(b)
            while sb2["role"] != "controller":  # statuses queued before the hand-over come first
                sb2 = await _first_status(b)
            await b.close()
            return sa["role"], sb["role"], viewer_pressed, controller_pressed, after, sb2["role"]

        roles = _run(_ws_url(page), two_pages)
        assert roles == ("controller", "viewer", set(), {"left_arrow"}, set(), "controller")


def test_the_dead_man_releases_every_key():
    with SteeringPage("127.0.0.1", 0, deadman_s=0.5) as page:

        async def press_then_silence(http, url):
            ws = await http.ws_connect(url)
            await _first_status(ws)
            t0 = time.monotonic()
            await ws.send_str(json.dumps({"type": "key", "code": "ArrowLeft", "down": True}))
            await ws.send_str(json.dumps({"type": "key", "code": "KeyW", "down": True}))
            while len(page.held_keys()) < 2 and time.monotonic() - t0 < 0.3:
                await asyncio.sleep(0.005)
            held = []
            while time.monotonic() - t0 < 1.2:  # no heartbeats
                held.append((time.monotonic() - t0, page.held_keys()))
                await asyncio.sleep(0.05)
            # Heartbeats keep a held key held.
            await ws.send_str(json.dumps({"type": "key", "code": "ArrowLeft", "down": True}))
            for _ in range(15):
                await ws.send_str(json.dumps({"type": "hb"}))
                await asyncio.sleep(0.1)
            kept = page.held_keys()
            await ws.send_str(json.dumps({"type": "release", "why": "was hidden"}))
            await asyncio.sleep(0.1)
            hidden = page.held_keys()
            await ws.close()
            return held, kept, hidden

        held, kept, hidden = _run(_ws_url(page), press_then_silence)
        assert held[0][1] == {"left_arrow", "w"}
        gone = [t for t, h in held if not h]
        assert gone and 0.45 <= gone[0] <= 0.8
        assert kept == {"left_arrow"} and hidden == set()


def test_bad_messages_are_dropped_and_the_connection_kept(caplog):
    with SteeringPage("127.0.0.1", 0, rate=20.0) as page:

        async def garbage(http, url):
            ws = await http.ws_connect(url)
            await _first_status(ws)
            await ws.send_str("{not json")
            await ws.send_str(json.dumps({"type": "key", "code": "Nope", "down": True}))
            await ws.send_str(json.dumps({"type": "key", "code": "ArrowLeft", "down": "yes"}))
            await ws.send_str(json.dumps({"type": "hb", "pad": "x" * 5000}))
            await ws.send_bytes(b"\x00\x01")
            await asyncio.sleep(0.1)
            dropped_bad = page.dropped
            for _ in range(200):  # a flood: the bucket holds 2 s worth, the rest is dropped
                await ws.send_str(json.dumps({"type": "hb"}))
            await asyncio.sleep(0.2)
            flood_dropped = page.dropped - dropped_bad
            await asyncio.sleep(1.0)  # refilled: the same connection still acts
            await ws.send_str(json.dumps({"type": "key", "code": "ArrowLeft", "down": True}))
            await asyncio.sleep(0.1)
            held = page.held_keys()
            closed = ws.closed
            await ws.close()
            return dropped_bad, flood_dropped, held, closed

        dropped_bad, flood_dropped, held, closed = _run(_ws_url(page), garbage)
    assert dropped_bad == 5
    assert 100 <= flood_dropped <= 165
    assert held == {"left_arrow"} and not closed
    assert "malformed" in caplog.text and "oversized" in caplog.text and "rate limit" in caplog.text


def test_a_port_in_use_names_the_port_and_the_flag():
    with SteeringPage("127.0.0.1", 0) as first:
        with pytest.raises(PortInUseError, match=rf"port {first.port} .* --port"):
            SteeringPage("127.0.0.1", first.port).start()
        from lerobot_flowcontrol.teleop.keys import KeySourceUnavailable

        with pytest.raises(KeySourceUnavailable, match=rf"port {first.port} .*browser:PORT"):
            BrowserKeySource({}, port=first.port).start()


def test_frames_and_status_reach_the_page():
    with SteeringPage("127.0.0.1", 0, max_fps=1000) as page:

        async def watch(http, url):
            ws = await http.ws_connect(url)
            await _first_status(ws)
            img = np.zeros((32, 48, 3), np.uint8)
            img[:, :24] = 255
            page.publish({"episode": 3}, {"scene": img, "wrist": img})
            got, status = {}, None
            while len(got) < 2 or status is None:
                msg = await ws.receive(timeout=5)
                if msg.type.name == "BINARY":
                    got[msg.data[0]] = msg.data[1:]
                elif json.loads(msg.data).get("episode") == 3:
                    status = json.loads(msg.data)
            await ws.close()
            return got, status

        got, status = _run(_ws_url(page), watch)
    from io import BytesIO

    from PIL import Image

    img = np.asarray(Image.open(BytesIO(got[0])))
    assert img.shape == (32, 48, 3) and img[:, :20].mean() > 200 and img[:, 28:].mean() < 50
    assert status["cameras"] == ["scene", "wrist"] and status["role"] == "controller"


def test_browser_key_source_specs():
    assert parse_browser_spec("browser") == ("127.0.0.1", 8765)
    assert parse_browser_spec("browser:9000") == ("127.0.0.1", 9000)
    assert parse_browser_spec("browser:0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_browser_spec("browser:[::1]:9000") == ("::1", 9000)
    from lerobot_flowcontrol.core.errors import SteeringInputError

    with pytest.raises(SteeringInputError, match="browser:PORT"):
        parse_browser_spec("browser:http")


def test_only_the_servers_own_page_connects_on_loopback():
    """Browsers apply no CORS to websockets: another site's page (its Origin) or a rebound DNS name
    (its Host) is refused, the server's own page is not."""
    with SteeringPage("127.0.0.1", 0) as page:

        async def connect(http, url, headers):
            import aiohttp

            try:
                ws = await http.ws_connect(url, headers=headers)
            except aiohttp.WSServerHandshakeError as e:
                return e.status
            await ws.close()
            return 101

        own = f"http://127.0.0.1:{page.port}"
        cases = [
            {"Origin": own},
            {"Origin": "https://evil.example"},
            {"Host": f"evil.example:{page.port}"},
        ]
        got = [_run(_ws_url(page), lambda http, url, h=h: connect(http, url, h)) for h in cases]
        assert got == [101, 403, 403]
        req = urllib.request.Request(page.url, headers={"Host": f"rebound.example:{page.port}"})
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req, timeout=5)
        assert e.value.code == 403


def test_a_key_release_passes_the_rate_limit():
    with SteeringPage("127.0.0.1", 0, rate=5.0) as page:

        async def flood_then_release(http, url):
            ws = await http.ws_connect(url)
            await _first_status(ws)
            await ws.send_str(json.dumps({"type": "key", "code": "ArrowLeft", "down": True}))
            for _ in range(50):
                await ws.send_str(json.dumps({"type": "hb"}))
            await ws.send_str(json.dumps({"type": "key", "code": "ArrowLeft", "down": False}))
            await asyncio.sleep(0.2)
            held = page.held_keys()
            await ws.send_str(json.dumps({"type": "key", "code": "ArrowLeft", "down": True, "t": 1e400}))
            await asyncio.sleep(0.1)
            await ws.close()
            return held, page.take_keydown()

        held, keydown = _run(_ws_url(page), flood_then_release)
    assert page.dropped >= 30 and held == set()
    assert keydown is None or np.isfinite(keydown)
