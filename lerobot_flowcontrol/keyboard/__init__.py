"""Keyboard steering: key sources, the key map, and keys -> IK -> the user action x_user."""

from .command import KeyboardSteering, KeyboardSteeringConfig
from .keys import (
    DEFAULT_KEYMAP,
    DesktopKeySource,
    KeySource,
    KeySourceUnavailable,
    KeyState,
    ScriptedKeySource,
    TerminalKeySource,
    make_key_source,
)

__all__ = [
    "DEFAULT_KEYMAP", "DesktopKeySource", "KeySource", "KeySourceUnavailable", "KeyState",
    "KeyboardSteering", "KeyboardSteeringConfig", "ScriptedKeySource", "TerminalKeySource", "make_key_source",
]
