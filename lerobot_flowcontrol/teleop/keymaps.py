"""Key maps and the commands they mean: which held keys are which command, and :class:`KeyState`.

Key maps (base frame: +x forward, +y left, +z up). ``arrows`` (default) follows LeRobot's keyboard
end-effector teleop (arrows for the horizontal plane, shift keys for z, ctrl keys for the gripper)
and adds letters for terminals, which cannot see shift or ctrl alone. ``ijkl`` avoids the arrows,
which ``lerobot-record``'s own desktop listener also reads (left = re-record, right = next episode).

| command | ``arrows`` | ``ijkl`` |
|---|---|---|
| forward (+x) / backward (-x) | up / down arrow | ``i`` / ``k`` |
| left (+y) / right (-y) | left / right arrow | ``j`` / ``l`` |
| up (+z) / down (-z) | right shift or ``w`` / left shift or ``s`` | ``u`` / ``m`` |
| close / open gripper | right ctrl or ``c`` / left ctrl or ``o`` | ``c`` / ``o`` |
| mark episode success / failure | ``y`` / ``n`` | ``y`` / ``n`` |
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_flowcontrol.core.errors import InvalidInputError

DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "forward": (1.0, 0.0, 0.0),
    "backward": (-1.0, 0.0, 0.0),
    "left": (0.0, 1.0, 0.0),
    "right": (0.0, -1.0, 0.0),
    "up": (0.0, 0.0, 1.0),
    "down": (0.0, 0.0, -1.0),
}
COMMANDS = tuple(DIRECTIONS) + ("gripper_close", "gripper_open", "mark_success", "mark_failure")

DEFAULT_KEYMAP: dict[str, str] = {
    "up_arrow": "forward",
    "down_arrow": "backward",
    "left_arrow": "left",
    "right_arrow": "right",
    "shift_r": "up",
    "shift": "down",
    "w": "up",
    "s": "down",
    "ctrl_r": "gripper_close",
    "ctrl_l": "gripper_open",
    "c": "gripper_close",
    "o": "gripper_open",
    "y": "mark_success",
    "n": "mark_failure",
}
IJKL_KEYMAP: dict[str, str] = {
    "i": "forward",
    "k": "backward",
    "j": "left",
    "l": "right",
    "u": "up",
    "m": "down",
    "c": "gripper_close",
    "o": "gripper_open",
    "y": "mark_success",
    "n": "mark_failure",
}
KEYMAPS = {"arrows": DEFAULT_KEYMAP, "ijkl": IJKL_KEYMAP}


def get_keymap(name: str) -> dict[str, str]:
    if name not in KEYMAPS:
        raise InvalidInputError(f"unknown keymap {name!r}; choose one of {sorted(KEYMAPS)}")
    return dict(KEYMAPS[name])


@dataclass(frozen=True)
class KeyState:
    """Commands held at one instant (key names already mapped through the key map)."""

    held: frozenset[str] = frozenset()

    @property
    def direction(self) -> np.ndarray:
        """Unit-norm Cartesian direction of the held direction keys (zeros if none or they cancel)."""
        v = np.zeros(3)
        for cmd in self.held:
            if cmd in DIRECTIONS:
                v += DIRECTIONS[cmd]
        n = np.linalg.norm(v)
        return v / n if n > 0 else v

    @property
    def gripper(self) -> float | None:
        """1.0 close, 0.0 open, None if neither (or both) gripper keys are held."""
        close, open_ = "gripper_close" in self.held, "gripper_open" in self.held
        if close == open_:
            return None
        return 1.0 if close else 0.0

    @property
    def active(self) -> bool:
        return bool(np.any(self.direction) or self.gripper is not None)

    @property
    def mark(self) -> bool | None:
        if "mark_success" in self.held:
            return True
        if "mark_failure" in self.held:
            return False
        return None

    def bitmask(self) -> int:
        return sum(1 << i for i, c in enumerate(COMMANDS) if c in self.held)


def map_keys(keys: set[str], keymap: dict[str, str]) -> KeyState:
    """The commands that held key names mean under ``keymap``."""
    return KeyState(frozenset(keymap[k] for k in keys if k in keymap))
