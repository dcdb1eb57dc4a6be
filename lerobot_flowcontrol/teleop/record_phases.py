"""Episode boundaries of ``lerobot-record``, which gives robots and teleops no episode signal."""

from __future__ import annotations

import logging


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
