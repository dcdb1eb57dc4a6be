"""``browser[:PORT]`` / ``browser:HOST:PORT``: the steering page as a key source for real robots.

``--teleop.key_source=browser`` (``lerobot-record`` with the ``flowcontrol_keyboard`` teleop) and
``--policy.key_source=browser`` (``lerobot-rollout``, ``lerobot-eval``) serve the page with the
robot's own camera images from the observation bus, and its keys go into the same path as every
other source (:class:`~lerobot_flowcontrol.teleop.policy_source.KeyboardPolicySource`). ``y`` /
``n`` mark success or failure as on the keyboard; ``r`` / space are not offered (the runner owns
the episodes).
"""

from __future__ import annotations

import numpy as np

from lerobot_flowcontrol.core.errors import SteeringInputError
from lerobot_flowcontrol.teleop.bus import BUS
from lerobot_flowcontrol.teleop.keymaps import KeyState, map_keys
from lerobot_flowcontrol.teleop.keys import KeySourceUnavailable

from .server import PortInUseError, SteeringPage

DEFAULT_PORT = 8765


def parse_browser_spec(spec: str) -> tuple[str, int]:
    """``browser`` | ``browser:PORT`` | ``browser:HOST:PORT`` -> (host, port)."""
    _, _, rest = spec.partition(":")
    host, port = "127.0.0.1", str(DEFAULT_PORT)
    if rest:
        host_part, sep, port_part = rest.rpartition(":")
        if sep:
            host, port = host_part.strip("[]"), port_part
        else:
            port = rest
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise SteeringInputError(
            f"key source {spec!r}: write browser, browser:PORT or browser:HOST:PORT (PORT 0..65535)"
        )
    return host, int(port)


class BrowserKeySource:
    """Keys held on the steering page (``source`` mode), through the key map."""

    def __init__(self, keymap: dict[str, str], host: str = "127.0.0.1", port: int = DEFAULT_PORT, spec=None):
        self.keymap = keymap
        flag = f"the key source ({spec or 'browser:PORT'})"
        self.page = SteeringPage(
            host, port, mode="source", flag=flag, title="flow control: steer the robot", keymap=keymap
        )
        self._started = False

    def start(self) -> None:
        if self._started:
            return
        try:
            self.page.start()
        except PortInUseError as e:  # the runners' "pick another source" error: no traceback
            raise KeySourceUnavailable(str(e)) from None
        self._started = True
        print(f"flow control: steer from {self.page.url}", flush=True)

    def stop(self) -> None:
        if self._started:
            self.page.stop()
            self._started = False

    def poll(self) -> KeyState:
        keys = map_keys(self.page.held_keys(), self.keymap)
        pub = BUS.latest()
        frames = {}
        if pub is not None:
            frames = {
                k: v
                for k, v in pub.observation.items()
                if isinstance(v, np.ndarray) and v.ndim == 3 and v.shape[-1] == 3
            }
        reading = BUS.latest_steering()  # the last tick's, as the key source made it
        self.page.publish(
            {
                "held_commands": sorted(keys.held),
                "mark": keys.mark,
                "tick": None if pub is None else pub.seq,
                "level": 0.0 if reading is None else reading.level,
            },
            frames,
        )
        return keys


def browser_key_source(spec: str, fps: float, keymap: dict[str, str]) -> BrowserKeySource:
    host, port = parse_browser_spec(spec)
    return BrowserKeySource(keymap, host=host, port=port, spec=spec)
