"""The live steering page: a web page where a person steers while watching (``lerobot-flowcontrol
play``), also a key source for real robots (``--policy.key_source=browser``)."""

from __future__ import annotations


def register() -> None:
    """Let key sources be ``browser[:PORT]`` (the server is imported when one is built)."""
    from lerobot_flowcontrol.teleop.keys import register_key_source

    def factory(spec, fps, keymap):
        from .key_source import browser_key_source

        return browser_key_source(spec, fps, keymap)

    register_key_source("browser", factory)
