"""The episode journal: what ``lerobot-record`` saved, kept so a crash loses at most the episode
in progress.

LeRobot keeps the data file's parquet writer and the episodes' metadata open in memory until
``finalize()``: after a ``kill -9`` (a power cut, an OOM kill, a driver segfault) the data file has
no footer and ``meta/episodes/`` does not exist, while ``meta/info.json``, ``meta/stats.json``,
``meta/tasks.parquet`` and the finished episodes' videos are complete. What is missing is what the
plugin's robot saw and was sent, so the robot lerobot-record drives writes it down:

- every tick of a recorded episode, the robot's scalar observation (what lerobot-record stores as
  ``observation.state``) and the action it was sent (``action``), kept in memory;
- at the episode boundary (lerobot-record's next "Recording episode" or "Stop recording" line,
  once ``meta/info.json`` counts the episode as saved), that episode and the steering log of its
  ticks are written to ``meta/flowcontrol_journal/episode-NNNNNN.json`` (written whole, then
  renamed, then synced). A re-recorded episode is dropped like LeRobot drops it.

Nothing is written inside the control loop. ``lerobot-flowcontrol recover ROOT``
(:mod:`lerobot_flowcontrol.data.recover`) rebuilds a valid LeRobotDataset of the saved episodes
from it; a run that ends normally attaches its steering log and deletes the journal.

The journal's frame source is the first plugin robot made under ``lerobot-record`` (a
``flowcontrol_tap`` is made before its inner robot, and its observation and action are the ones
recorded); the steering log is the one of the recorder that attaches
(:class:`~lerobot_flowcontrol.data.steer_log.SteerRecorder`).
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from lerobot_flowcontrol.core.errors import InvalidInputError
from lerobot_flowcontrol.teleop.record_phases import watch_record_phases
from lerobot_flowcontrol.teleop.runner_args import flag_values, runner_name

from .steer_log import (
    JOURNAL_DIR,
    attaching_recorder,
    dataset_root_from_argv,
    observation_scalars,
    stamped_root,
    stamps_repo_id,
)

FORMAT = 1
#: The runners whose episodes the journal follows (its boundaries are lerobot-record's log lines).
JOURNALLED_RUNNERS = ("lerobot-record", "lerobot_record")

logger = logging.getLogger(__name__)


def journal_file(root: str | Path, episode_index: int) -> Path:
    return Path(root) / JOURNAL_DIR / f"episode-{episode_index:06d}.json"


class UnrecoveredCrashError(InvalidInputError):
    pass


def refuse_unrecovered(root: str | Path) -> None:
    """A dataset whose last recording crashed is recovered before anything records into it again."""
    if (Path(root) / JOURNAL_DIR).is_dir():
        raise UnrecoveredCrashError(
            f"{root} holds the journal of a recording that did not finish (the process was killed): run "
            f"`lerobot-flowcontrol recover {root}` first, then record again with --resume=true"
        )


class EpisodeJournal:
    """The journal of one ``lerobot-record`` dataset (see module doc)."""

    def __init__(self, root: str, stamped_since: float | None) -> None:
        self._root_hint = root
        self._stamped_since = stamped_since
        self.root: Path | None = None if stamped_since is not None else Path(root)
        self.task = flag_values(("--dataset.single_task",)).get("--dataset.single_task")
        self.episode: int | None = None  # the index the episode in progress will be saved under
        self._state: list[list[float]] = []
        self._action: list[list[float]] = []
        self._names: tuple[list[str], list[str]] | None = None
        self._pending: list[float] | None = None
        self._steer_written = 0  # entries of the attaching recorder's log already in a journal file
        self.written: list[tuple[int, int, float]] = []  # (episode, frames, seconds at the boundary)
        self._phases = watch_record_phases()
        self._phases.subscribe(self.boundary)

    # -- per tick (memory only) ----------------------------------------------------------------
    def observe(self, observation: dict) -> None:
        """The observation the robot returns this tick (kept only while an episode records)."""
        if self._phases.phase != "episode":
            self._pending = None
            return
        if self._names is None:  # the robot's features are fixed: its scalar names once
            self._names = (observation_scalars(observation), [])
        self._pending = [float(observation[k]) for k in self._names[0]]

    def act(self, action: dict) -> None:
        """The action the robot is sent for that observation: with it, one recorded frame."""
        if self._pending is None:
            return
        if not self._names[1]:
            self._names = (self._names[0], list(action))
        self._state.append(self._pending)
        self._action.append([float(action[k]) for k in self._names[1]])
        self._pending = None

    # -- at the boundary -----------------------------------------------------------------------
    def boundary(self, phase: str, episode_index: int | None) -> None:
        if phase == "reset":
            return
        # An episode lerobot-record discarded (re-recorded) or never saved is dropped here too.
        if self.episode is not None and self._state and self._saved_episodes() > self.episode:
            self._write(self.episode)
        self._state, self._action, self._pending = [], [], None
        self.episode = episode_index if phase == "episode" else None

    def _resolve_root(self) -> Path | None:
        if self.root is None:
            self.root = stamped_root(self._root_hint, self._stamped_since)
        return self.root

    def _saved_episodes(self) -> int:
        root = self._resolve_root()
        info = None if root is None else root / "meta" / "info.json"
        if info is None or not info.is_file():
            return 0
        return int(json.loads(info.read_text()).get("total_episodes", 0))

    def _steer_entries(self) -> tuple[list[dict], int | None]:
        """The attaching recorder's log entries since the last journal file, and its action width."""
        recorder = attaching_recorder(self._root_hint)
        if recorder is None:
            return [], None
        log = recorder.log
        entries = log.entries[self._steer_written :]
        self._steer_written = len(log.entries)
        return entries, log.action_dim

    def _write(self, episode_index: int) -> None:
        t0 = time.perf_counter()
        steer, action_dim = self._steer_entries()
        record = {
            "format": FORMAT,
            "episode_index": episode_index,
            "task": self.task,
            "state_names": self._names[0],
            "action_names": self._names[1],
            "state": self._state,
            "action": self._action,
            "steer_action_dim": action_dim,
            "steer_log": steer,
        }
        path = journal_file(self.root, episode_index)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        with tmp.open("w") as fh:
            json.dump(record, fh)
            fh.flush()
            os.fsync(fh.fileno())
        tmp.replace(path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
        seconds = time.perf_counter() - t0
        self.written.append((episode_index, len(self._state), seconds))
        logger.info(
            f"flowcontrol: episode {episode_index} journalled for crash recovery ({len(self._state)} frames, "
            f"{seconds * 1000:.1f} ms at the episode boundary)"
        )

    def close(self) -> None:
        self._phases.unsubscribe(self.boundary)
        for key, (_, journal) in list(_JOURNALS.items()):
            if journal is self:
                del _JOURNALS[key]


def read_journal(root: str | Path) -> dict[int, dict]:
    """The journalled episodes of ``root``, by episode index."""
    out = {}
    for path in sorted((Path(root) / JOURNAL_DIR).glob("episode-*.json")):
        record = json.loads(path.read_text())
        if record.get("format") != FORMAT:
            raise InvalidInputError(
                f"{path}: journal format {record.get('format')}, this version reads {FORMAT}"
            )
        record["state"] = np.asarray(record["state"], dtype=np.float32)
        record["action"] = np.asarray(record["action"], dtype=np.float32)
        out[int(record["episode_index"])] = record
    return out


# dataset root -> its journal; the robot that made it is its frame source.
_JOURNALS: dict[str, tuple[object, EpisodeJournal]] = {}


def journal_for(robot) -> EpisodeJournal | None:
    """The journal ``robot`` writes frames to: under ``lerobot-record``, for the first plugin robot
    made (the one the runner drives); None otherwise."""
    if runner_name() not in JOURNALLED_RUNNERS:
        return None
    root = dataset_root_from_argv()
    if root is None:
        return None
    key = str(Path(root).resolve())
    if key in _JOURNALS:
        return None  # an inner robot: the robot around it journals what the runner records
    refuse_unrecovered(root)
    journal = EpisodeJournal(root, time.time() if stamps_repo_id() else None)
    _JOURNALS[key] = (robot, journal)
    return journal
