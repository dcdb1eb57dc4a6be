"""Episode boundaries of ``lerobot-record``, which gives robots and teleops no episode signal."""

from __future__ import annotations

import logging
import re
from collections.abc import Callable

_RECORDING = re.compile(r"Recording episode (\d+)")


class RecordPhases(logging.Handler):
    """Episode boundaries of ``lerobot-record``, read from its own log lines.

    ``lerobot-record`` gives robots and teleops no episode signal, but it logs
    "Recording episode N" before each episode (N: the dataset's episode count, so the index the
    episode will be saved under), "Reset the environment" before each reset period and "Stop
    recording" when its loop ends (``log_say``, whatever ``--play_sounds``). Listening to those
    records lets the simulated robot start a fresh trial, the teleop restart its scripted keys
    exactly at episode starts and the episode journal write each saved episode, with LeRobot
    unpatched.

    Listeners (:meth:`subscribe`) are called in the runner's thread, at the boundary, with the
    phase entered (``"episode"``, ``"reset"``, ``"stop"``) and the episode index for
    ``"episode"`` (else None).
    """

    def __init__(self) -> None:
        super().__init__(level=logging.INFO)
        self.episode_starts = 0
        self.phase = "idle"
        self.episode_index: int | None = None
        self._listeners: list[Callable[[str, int | None], None]] = []

    def subscribe(self, listener: Callable[[str, int | None], None]) -> None:
        if listener not in self._listeners:
            self._listeners.append(listener)

    def unsubscribe(self, listener: Callable[[str, int | None], None]) -> None:
        if listener in self._listeners:
            self._listeners.remove(listener)

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = record.getMessage()
        except Exception:  # noqa: BLE001 - a foreign log record we cannot format
            return
        if msg.startswith("Recording episode"):
            self.episode_starts += 1
            self.phase = "episode"
            m = _RECORDING.match(msg)
            self.episode_index = int(m[1]) if m else None
        elif msg.startswith("Reset the environment"):
            self.phase = "reset"
        elif msg.startswith("Stop recording"):
            self.phase = "stop"
        else:
            return
        for listener in list(self._listeners):
            try:
                listener(self.phase, self.episode_index if self.phase == "episode" else None)
            except Exception:  # noqa: BLE001 - a listener's failure must not end the recording
                logging.getLogger(__name__).exception(
                    f"a listener of lerobot-record's {self.phase!r} phase failed"
                )


PHASES = RecordPhases()


def watch_record_phases() -> RecordPhases:
    root = logging.getLogger()
    if PHASES not in root.handlers:
        root.addHandler(PHASES)
    return PHASES
