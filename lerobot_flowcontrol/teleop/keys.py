"""Key sources: which keys are held now, behind one small interface (:class:`KeySource`).

- ``desktop``: pynput listener, needs an X display (as LeRobot's own keyboard teleop);
- ``terminal``: raw stdin in cbreak mode, for SSH sessions; a terminal sends no key-release
  events, so a key counts as held for ``hold_s`` after its last byte (auto-repeat keeps it held);
- ``scripted``: a timed schedule of held keys, for tests and simulated operators. Its clock is the
  number of ``poll()`` calls divided by the control rate, so runs are deterministic;
- more kinds through :func:`register_key_source` (the simulation registers ``operator``, a
  simulated person, from the plugin entry module).

What the keys mean is :mod:`.keymaps`.
"""

from __future__ import annotations

import os
import select
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from lerobot_flowcontrol.core.errors import FlowControlError, SteeringInputError

from .keymaps import DEFAULT_KEYMAP, KeyState, get_keymap, map_keys


class KeySourceUnavailable(FlowControlError, RuntimeError):  # noqa: N818 - the documented name
    """The chosen key source cannot run here; the message says which one to pick instead."""


class KeySource(Protocol):
    def start(self) -> None: ...
    def stop(self) -> None: ...
    def poll(self) -> KeyState: ...


@dataclass
class ScriptedKeySource:
    """Held keys from a schedule of ``(start_s, end_s, key)`` with key names of the key map.

    Each :meth:`poll` advances the clock by ``1 / fps``; :meth:`press` / :meth:`release` let a
    simulated operator drive it live instead.
    """

    fps: float  # the control rate: one poll per control period
    schedule: list[tuple[float, float, str]] = field(default_factory=list)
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
        return map_keys(keys, self.keymap)

    @classmethod
    def parse(cls, text: str, fps: float) -> ScriptedKeySource:
        """``"left_arrow@0-1.5,c@2-2.5"`` -> hold left from 0 to 1.5 s, c from 2 to 2.5 s."""
        schedule = []
        for item in filter(None, (p.strip() for p in text.split(","))):
            try:
                key, span = item.split("@")
                s, e = span.split("-")
                schedule.append((float(s), float(e), key.strip()))
            except ValueError as err:
                raise SteeringInputError(
                    f"bad scripted key item {item!r}; expected KEY@START-END like left_arrow@0-1.5"
                ) from err
        return cls(fps=fps, schedule=schedule)


_TERMINAL_ESCAPES = {
    "\x1b[A": "up_arrow",
    "\x1b[B": "down_arrow",
    "\x1b[C": "right_arrow",
    "\x1b[D": "left_arrow",
}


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
                        buf = buf[len(esc) :]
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
        return map_keys({k for k, t in self._last.items() if now - t < self.hold_s}, self.keymap)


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
        return map_keys(set(self._held), self.keymap)


KeySourceFactory = Callable[[str, float, dict[str, str]], KeySource]


def _auto(spec: str, fps: float, keymap: dict[str, str]) -> KeySource:
    if os.environ.get("DISPLAY"):
        return DesktopKeySource(keymap=keymap)
    if sys.stdin.isatty():
        return TerminalKeySource(keymap=keymap)
    raise KeySourceUnavailable(
        "no usable key source: there is no display (for key_source=desktop) and stdin is not a "
        "terminal (for key_source=terminal). Pick key_source=scripted:<KEY@START-END,...> for "
        "unattended runs, or run from a terminal / desktop session."
    )


def _scripted(spec: str, fps: float, keymap: dict[str, str]) -> KeySource:
    src = ScriptedKeySource.parse(spec.partition(":")[2], fps=fps)
    src.keymap = keymap
    return src


#: kind -> factory(spec, fps, keymap); the built-in kinds, and those added by register_key_source.
_KINDS: dict[str, KeySourceFactory] = {
    "desktop": lambda spec, fps, keymap: DesktopKeySource(keymap=keymap),
    "terminal": lambda spec, fps, keymap: TerminalKeySource(keymap=keymap),
    "scripted": _scripted,
    "auto": _auto,
}


def register_key_source(kind: str, factory: KeySourceFactory) -> None:
    """Make ``make_key_source("<kind>[:<options>]")`` call ``factory(spec, fps, keymap)``."""
    _KINDS[kind] = factory


def make_key_source(spec: str, fps: float, keymap: str = "arrows") -> KeySource:
    """``desktop`` | ``terminal`` | ``scripted:<KEY@START-END,...>`` | ``auto`` | a registered kind.

    ``fps`` is the control rate (the embodiment's), the clock of scripted keys. ``auto`` picks
    desktop when a display exists, else the terminal when stdin is a TTY, else fails with a
    message that says which source to pick.
    """
    km = get_keymap(keymap)
    kind = spec.partition(":")[0]
    if kind not in _KINDS:
        hint = (
            "; operator:<skill> is a simulated person, available once the plugin is loaded "
            "(import lerobot_policy_flowcontrol)"
            if "operator" not in _KINDS
            else ""
        )
        raise SteeringInputError(
            f"unknown key source {spec!r}; choose one of {sorted(_KINDS)} (scripted takes :<KEY@START-END,...>"
            + (
                ", operator takes :<expert|average|novice>[,target=...][,seed=N], simulated person, sim only"
                if "operator" in _KINDS
                else ""
            )
            + ")"
            + hint
        )
    return _KINDS[kind](spec, fps, km)
