"""The escalation level: how much harder steering pushes while the robot does not follow the keys.

:class:`Escalation` is updated once per control tick with the TCP position and the Cartesian
velocity the held keys ask for, and gives the level in [0, 1] that
:class:`~lerobot_flowcontrol.core.config.EscalationConfig` describes (and turns into K and a key
speed). It measures what a person sees: whether the gripper moves the way they press.
"""

from __future__ import annotations

import math
import threading
from collections import deque

import numpy as np

from lerobot_flowcontrol.core.config import EscalationConfig


class Escalation:
    """The escalation state of one key source (one robot)."""

    def __init__(self, config: EscalationConfig, control_hz: float) -> None:
        self.config = config
        self.dt = 1.0 / control_hz
        self.window = max(1, round(config.window_s * control_hz))
        # (ticks since the press began, TCP): a reading may come several ticks after the last one
        # (a policy sampling once per chunk under RTC); speeds are over the ticks that passed.
        self._tcp: deque[tuple[int, np.ndarray]] = deque()
        self._ticks = 0
        self._lock = threading.Lock()  # reset() may come from another thread than update()
        self.reset()

    def reset(self) -> None:
        """A new episode: no pressure, no motion seen."""
        with self._lock:
            self.pressure = 0.0
            self._released_for = math.inf
            self._last_direction: np.ndarray | None = None
            self._rise_s = self.config.calm_rise_s
            self._tcp.clear()
            self._ticks = 0
            #: The TCP's speed along the held direction over the window, m/s (None: not measured).
            self.following_speed: float | None = None

    @property
    def level(self) -> float:
        if not self.config.enabled:
            return 0.0
        n = self.config.levels
        return math.floor(self.pressure * n + 1e-9) / n

    def update(self, tcp: np.ndarray | None, velocity: np.ndarray, ticks: int = 1) -> float:
        """A reading ``ticks`` control ticks after the last one (1: the next tick; 0: the same tick
        again, nothing changes): the TCP position (m; may be None while no direction is asked) and
        the velocity the keys ask for (m/s, before any escalation); returns the level."""
        if ticks <= 0:
            return self.level
        with self._lock:
            self._update(
                None if tcp is None else np.asarray(tcp, dtype=float),
                np.asarray(velocity, dtype=float),
                ticks,
            )
        return self.level

    def _update(self, tcp: np.ndarray | None, velocity: np.ndarray, ticks: int) -> None:
        cfg = self.config
        elapsed = ticks * self.dt
        speed = float(np.linalg.norm(velocity))
        self.following_speed = None
        if speed > 0:
            if tcp is None:
                raise ValueError("Escalation.update needs the TCP position while a direction is held")
            direction = velocity / speed
            if self._released_for > 0:
                # A press starts: what the arm did before it says nothing of how it answers it.
                self._tcp.clear()
                self._ticks = 0
                calm = self._released_for >= cfg.calm_s - 1e-6  # a sum of ticks
                self._rise_s = cfg.calm_rise_s if calm else cfg.rise_s
            if self._last_direction is not None and float(direction @ self._last_direction) < 0:
                self.pressure = 0.0  # the person turned back: the arm went too far
            self._last_direction = direction
            self._released_for = 0.0
            self._ticks += ticks if self._tcp else 0
            self._tcp.append((self._ticks, tcp))
            while len(self._tcp) > 2 and self._ticks - self._tcp[1][0] >= self.window:
                self._tcp.popleft()
            span = self._ticks - self._tcp[0][0]
            if span >= self.window:
                self.following_speed = float((tcp - self._tcp[0][1]) @ direction) / (span * self.dt)
                deficit = cfg.follow_ratio * speed - self.following_speed
                if deficit > 0:
                    # At rest the pressure rises in the press's rise time; moving away from the
                    # key, up to 3x faster.
                    rate = min(3.0, deficit / (cfg.follow_ratio * speed))
                    self.pressure += rate * elapsed / self._rise_s
                else:
                    self.pressure -= elapsed / cfg.fall_s
        else:
            self._released_for += elapsed
            if self._released_for > cfg.memory_s:
                self.pressure -= elapsed / cfg.fall_s
        self.pressure = min(1.0, max(0.0, self.pressure))
