"""The observation bus: how a teleoperator that runs a policy sees the robot's observation.

``lerobot-record`` reads ``robot.get_observation()`` and then calls ``teleop.get_action()`` with no
argument, in the same tick. Robots of this plugin (the simulated robots, and the ``flowcontrol_tap``
wrapper around any LeRobot robot) publish every observation here; the ``flowcontrol_keyboard``
teleop reads the latest one. Both run in the same process, so this is a plain shared slot.

The other direction: a key source publishes each reading (the keys held, the user action) so the
robot can log it with the tick it steered; that is how every runner's recordings get the
``steer.*`` features, also those the teleop is not part of (``lerobot-rollout``).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Published:
    observation: dict[str, Any]
    # Facts the robot adds: its embodiment's name, ``tick`` (the robot's count of observations, one
    # per control tick: a key source's clock when the policy samples several chunks a tick), and
    # in the sim the success test, the raw joint state and the env itself (for simulated operators).
    extras: dict[str, Any] = field(default_factory=dict)
    seq: int = 0
    stamp: float = 0.0


@dataclass
class SteeringReading:
    """One poll of a key source: the held keys (a ``KeyState``) and the user action made from them
    (a ``SteeringInput``, or None when no key steers)."""

    keys: Any
    input: Any = None
    stamp: float = 0.0
    level: float = 0.0  # the escalation level (also while no key is held: it is kept a while)


class ObservationBus:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: Published | None = None
        self._steering: SteeringReading | None = None
        self._seq = 0

    def publish(self, observation: dict[str, Any], **extras: Any) -> None:
        with self._lock:
            self._seq += 1
            self._latest = Published(observation, extras, self._seq, time.monotonic())

    def latest(self) -> Published | None:
        with self._lock:
            return self._latest

    def publish_steering(self, keys: Any, steering_input: Any = None, level: float = 0.0) -> None:
        with self._lock:
            self._steering = SteeringReading(keys, steering_input, time.monotonic(), level)

    def latest_steering(self) -> SteeringReading | None:
        with self._lock:
            return self._steering

    def clear(self) -> None:
        with self._lock:
            self._latest = None
            self._steering = None


BUS = ObservationBus()
