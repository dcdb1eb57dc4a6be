"""Key sources and the key map: which keys are held now, and what they mean.

Three sources behind one small interface (:class:`KeySource`):

- ``desktop``: pynput listener, needs an X display (as LeRobot's own keyboard teleop);
- ``terminal``: raw stdin in cbreak mode, for SSH sessions; a terminal sends no key-release
  events, so a key counts as held for ``hold_s`` after its last byte (auto-repeat keeps it held);
- ``scripted``: a timed schedule of held keys, for tests and simulated operators. Its clock is the
  number of ``poll()`` calls divided by the control rate, so runs are deterministic.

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

import os
import select
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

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
    "i": "forward", "k": "backward", "j": "left", "l": "right", "u": "up", "m": "down",
    "c": "gripper_close", "o": "gripper_open", "y": "mark_success", "n": "mark_failure",
}
KEYMAPS = {"arrows": DEFAULT_KEYMAP, "ijkl": IJKL_KEYMAP}


def get_keymap(name: str) -> dict[str, str]:
    if name not in KEYMAPS:
        raise ValueError(f"unknown keymap {name!r}; choose one of {sorted(KEYMAPS)}")
    return dict(KEYMAPS[name])


class KeySourceUnavailable(RuntimeError):
    """The chosen key source cannot run here; the message says which one to pick instead."""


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


class KeySource(Protocol):
    def start(self) -> None: ...
    def stop(self) -> None: ...
    def poll(self) -> KeyState: ...


def _map(keys: set[str], keymap: dict[str, str]) -> KeyState:
    return KeyState(frozenset(keymap[k] for k in keys if k in keymap))


@dataclass
class ScriptedKeySource:
    """Held keys from a schedule of ``(start_s, end_s, key)`` with key names of the key map.

    Each :meth:`poll` advances the clock by ``1 / fps``; :meth:`press` / :meth:`release` let a
    simulated operator drive it live instead.
    """

    schedule: list[tuple[float, float, str]] = field(default_factory=list)
    fps: float = 15.0
    keymap: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_KEYMAP))
    _t: float = 0.0
    _live: set[str] = field(default_factory=set)

    def start(self) -> None:
        self._t = 0.0

    def stop(self) -> None:
        pass

    def press(self, key: str) -> None:
        self._live.add(key)

    def release(self, key: str) -> None:
        self._live.discard(key)

    def reset_clock(self) -> None:
        self._t = 0.0

    def poll(self) -> KeyState:
        keys = {k for s, e, k in self.schedule if s <= self._t < e} | self._live
        self._t += 1.0 / self.fps
        return _map(keys, self.keymap)

    @classmethod
    def parse(cls, text: str, fps: float = 15.0) -> "ScriptedKeySource":
        """``"left_arrow@0-1.5,c@2-2.5"`` -> hold left from 0 to 1.5 s, c from 2 to 2.5 s."""
        schedule = []
        for item in filter(None, (p.strip() for p in text.split(","))):
            try:
                key, span = item.split("@")
                s, e = span.split("-")
                schedule.append((float(s), float(e), key.strip()))
            except ValueError as err:
                raise ValueError(f"bad scripted key item {item!r}; expected KEY@START-END like left_arrow@0-1.5") from err
        return cls(schedule=schedule, fps=fps)


_TERMINAL_ESCAPES = {"\x1b[A": "up_arrow", "\x1b[B": "down_arrow", "\x1b[C": "right_arrow", "\x1b[D": "left_arrow"}


@dataclass
class TerminalKeySource:
    """Keys from the controlling terminal (works over SSH); a key is held ``hold_s`` after its last byte."""

    keymap: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_KEYMAP))
    hold_s: float = 0.15
    _last: dict[str, float] = field(default_factory=dict)
    _thread: threading.Thread | None = None
    _stop: threading.Event = field(default_factory=threading.Event)
    _old: list | None = None

    def start(self) -> None:
        if not sys.stdin.isatty():
            raise KeySourceUnavailable(
                "the terminal key source needs an interactive terminal (stdin is not a TTY); "
                "use key_source=desktop on a machine with a display, or key_source=scripted:<schedule>"
            )
        import termios
        import tty

        fd = sys.stdin.fileno()
        self._old = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        self._stop.clear()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        fd = sys.stdin.fileno()
        buf = ""
        while not self._stop.is_set():
            r, _, _ = select.select([fd], [], [], 0.05)
            if not r:
                continue
            buf += os.read(fd, 32).decode(errors="ignore")
            while buf:
                for esc, name in _TERMINAL_ESCAPES.items():
                    if buf.startswith(esc):
                        self._last[name] = time.monotonic()
                        buf = buf[len(esc):]
                        break
                else:
                    if buf.startswith("\x1b") and len(buf) < 3:
                        break  # wait for the rest of an escape sequence
                    self._last[buf[0].lower()] = time.monotonic()
                    buf = buf[1:]

    def stop(self) -> None:
        self._stop.set()
        if self._old is not None:
            import termios

            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self._old)
            self._old = None

    def poll(self) -> KeyState:
        now = time.monotonic()
        return _map({k for k, t in self._last.items() if now - t < self.hold_s}, self.keymap)


_PYNPUT_NAMES = {"up": "up_arrow", "down": "down_arrow", "left": "left_arrow", "right": "right_arrow"}


@dataclass
class DesktopKeySource:
    """Keys from the desktop session through pynput (press and release events); needs a display."""

    keymap: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_KEYMAP))
    _held: set[str] = field(default_factory=set)
    _listener: object = None

    def start(self) -> None:
        if not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
            raise KeySourceUnavailable(
                "the desktop key source needs a display (DISPLAY is not set; pynput cannot listen). "
                "Over SSH use key_source=terminal; in tests use key_source=scripted:<schedule>"
            )
        try:
            from pynput import keyboard
        except Exception as e:  # noqa: BLE001 - pynput raises various errors without a backend
            raise KeySourceUnavailable(
                f"the desktop key source could not start pynput ({type(e).__name__}: {e}); "
                "use key_source=terminal over SSH, or key_source=scripted:<schedule>"
            ) from e
        lock = threading.Lock()

        def name(key) -> str:
            if hasattr(key, "char") and key.char:
                return key.char.lower()
            raw = getattr(key, "name", str(key))
            return _PYNPUT_NAMES.get(raw, raw)

        def on_press(key):
            with lock:
                self._held.add(name(key))

        def on_release(key):
            with lock:
                self._held.discard(name(key))

        self._listener = keyboard.Listener(on_press=on_press, on_release=on_release)
        self._listener.start()

    def stop(self) -> None:
        if self._listener is not None:
            self._listener.stop()
            self._listener = None

    def poll(self) -> KeyState:
        return _map(set(self._held), self.keymap)


def make_key_source(spec: str, fps: float = 15.0, keymap: str = "arrows") -> KeySource:
    """``desktop`` | ``terminal`` | ``scripted:<KEY@START-END,...>`` | ``operator:<skill>,...`` | ``auto``.

    ``auto`` picks desktop when a display exists, else the terminal when stdin is a TTY, else
    fails with a message that says which source to pick.
    """
    km = get_keymap(keymap)
    if spec == "desktop":
        return DesktopKeySource(keymap=km)
    if spec == "terminal":
        return TerminalKeySource(keymap=km)
    if spec.startswith("operator"):
        # A simulated person pressing the keys live (reads the sim from the observation bus).
        from lerobot_flowcontrol.operators import OperatorKeySource, make_operator

        src = OperatorKeySource(make_operator(spec), fps=fps)
        src.keymap = dict(DEFAULT_KEYMAP)
        return src
    if spec.startswith("scripted"):
        src = ScriptedKeySource.parse(spec.partition(":")[2], fps=fps)
        src.keymap = km
        return src
    if spec == "auto":
        if os.environ.get("DISPLAY"):
            return DesktopKeySource(keymap=km)
        if sys.stdin.isatty():
            return TerminalKeySource(keymap=km)
        raise KeySourceUnavailable(
            "no usable key source: there is no display (for key_source=desktop) and stdin is not a "
            "terminal (for key_source=terminal). Pick key_source=scripted:<KEY@START-END,...> for "
            "unattended runs, or run from a terminal / desktop session."
        )
    raise ValueError(f"unknown key source {spec!r}; choose desktop, terminal, scripted:<schedule>, "
                     "operator:<expert|average|novice>[,goal=...][,seed=N] (simulated person, sim only) or auto")
