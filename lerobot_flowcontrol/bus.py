"""The observation bus: how a teleoperator that runs a policy sees the robot's observation.

``lerobot-record`` reads ``robot.get_observation()`` and then calls ``teleop.get_action()`` with no
argument, in the same tick. Robots of this plugin (the simulated Panda, and the ``flowcontrol_tap``
wrapper around any LeRobot robot) publish every observation here; the ``flowcontrol_keyboard``
teleop reads the latest one. Both run in the same process, so this is a plain shared slot.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Published:
    observation: dict[str, Any]
    extras: dict[str, Any] = field(default_factory=dict)  # e.g. the sim's success flag, raw joint state
    seq: int = 0
    stamp: float = 0.0


class ObservationBus:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: Published | None = None
        self._seq = 0

    def publish(self, observation: dict[str, Any], **extras: Any) -> None:
        with self._lock:
            self._seq += 1
            self._latest = Published(observation, extras, self._seq, time.monotonic())

    def latest(self) -> Published | None:
        with self._lock:
            return self._latest

    def clear(self) -> None:
        with self._lock:
            self._latest = None


BUS = ObservationBus()


class RecordPhases(logging.Handler):
    """Episode boundaries of ``lerobot-record``, read from its own log lines.

    ``lerobot-record`` gives robots and teleops no episode signal, but it logs
    "Recording episode N" before each episode and "Reset the environment" before each reset
    period (``log_say``). Listening to those records lets the simulated robot start a fresh trial
    and the teleop restart its scripted keys exactly at episode starts, with LeRobot unpatched.
    """

    def __init__(self) -> None:
        super().__init__(level=logging.INFO)
        self.episode_starts = 0
        self.phase = "idle"

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = record.getMessage()
        except Exception:  # noqa: BLE001 - a foreign log record we cannot format
            return
        if msg.startswith("Recording episode"):
            self.episode_starts += 1
            self.phase = "episode"
        elif msg.startswith("Reset the environment"):
            self.phase = "reset"


PHASES = RecordPhases()


def watch_record_phases() -> RecordPhases:
    root = logging.getLogger()
    if PHASES not in root.handlers:
        root.addHandler(PHASES)
    return PHASES


class NeedsNoCalibration:
    """Calibration hooks for devices of this plugin, which have nothing to calibrate."""

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass
