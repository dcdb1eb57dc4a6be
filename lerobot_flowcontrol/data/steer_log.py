"""Steering features and success labels for datasets recorded with ``lerobot-record`` and
``lerobot-rollout`` (its ``episodic``, ``sentry`` and ``highlight`` strategies).

Both runners build their dataset from the robot's features only, so nobody can add frame features
while recording. A :class:`SteerRecorder` logs every tick instead (the observed state, the keys,
the Cartesian command, the user action, the sim's success flag), and afterwards the log is attached
to the dataset with LeRobot's own ``dataset_tools.modify_features``:

- ``steer.active`` (bool), ``steer.keys`` (int bitmask over ``teleop.keymaps.COMMANDS``),
  ``steer.cartesian`` (3 floats, m/s), ``steer.user_action`` (the embodiment's action width, robot
  units, the first steered step), ``steer.level`` (the escalation level in [0, 1], see
  ``core.config.EscalationConfig``), ``next.success`` (bool: the sim's success test, or the operator's mark);
- ``meta/flowcontrol_episodes.jsonl``: one record per episode with ``success`` and its source
  (``keys`` when the operator marked it with y / n, else ``sim``).

Recorded frames are a subsequence of the logged ticks (reset periods are not recorded); they are
matched in order on the observed state, which the frame and its tick share exactly.

Who logs: the ``flowcontrol_keyboard`` teleop when it runs (it sees the keys it acted on), else the
plugin's robot (the simulated robots, ``flowcontrol_tap``), which pairs each observation with the
reading the policy's key source published on the bus (the latest: the keys held). One dataset gets
one log: recorders claim it, and only the strongest claim attaches (the teleop's, else the robot
made last: inside a tap, the inner simulated robot). A robot claims the dataset of the runner's
``--dataset.root`` only under the recording runners (``lerobot-record``, ``lerobot-rollout``), never
a dataset another CLI merely reads (``lerobot-replay``).
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_flowcontrol.core.errors import InputNotFoundError
from lerobot_flowcontrol.teleop.keymaps import KeyState
from lerobot_flowcontrol.teleop.runner_args import RECORDING_RUNNERS, display_mode, flag_values, runner_name

LOG_FILE = "meta/flowcontrol_steer_log.jsonl"
EPISODES_FILE = "meta/flowcontrol_episodes.jsonl"
#: The episode journal of a recording in progress (``data.journal``): gone once the run ends normally.
JOURNAL_DIR = "meta/flowcontrol_journal"
ADDED_FEATURES = (
    "steer.active",
    "steer.keys",
    "steer.cartesian",
    "steer.user_action",
    "steer.level",
    "next.success",
)


def added_features(action_dim: int) -> dict[str, dict]:
    """The attached features' specs; ``steer.user_action`` has the embodiment's action width."""
    return {
        "steer.active": {"dtype": "bool", "shape": (1,), "names": None},
        "steer.keys": {"dtype": "int64", "shape": (1,), "names": None},
        "steer.cartesian": {"dtype": "float32", "shape": (3,), "names": ["vx", "vy", "vz"]},
        "steer.user_action": {"dtype": "float32", "shape": (action_dim,), "names": None},
        "steer.level": {"dtype": "float32", "shape": (1,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    }


# The simulated robot's object poses: lerobot-record only stores a robot's scalar and image
# features, so a state-only policy's ``observation.environment_state`` is attached from the log.
ENV_STATE = "observation.environment_state"


@dataclass
class SteerLog:
    action_dim: int  # the embodiment's: width of steer.user_action
    entries: list[dict] = field(default_factory=list)

    def append(
        self,
        *,
        state,
        keys,
        cartesian,
        user_action,
        is_success: bool,
        trial: int = -1,
        environment_state=None,
        level: float = 0.0,
    ) -> None:
        self.entries.append(
            {
                "environment_state": None
                if environment_state is None
                else np.asarray(environment_state, dtype=np.float32).tolist(),
                "state": np.asarray(state, dtype=np.float32).tolist(),
                "keys": int(keys.bitmask()),
                "active": bool(keys.active),
                "mark": None if keys.mark is None else bool(keys.mark),
                "cartesian": [0.0, 0.0, 0.0] if cartesian is None else [float(x) for x in cartesian],
                "user_action": [0.0] * self.action_dim
                if user_action is None
                else [float(x) for x in user_action],
                "is_success": bool(is_success),
                "trial": int(trial),
                "level": float(level),
            }
        )


def observation_scalars(observation: dict) -> list[str]:
    """The robot's scalar observation entries, in order (what LeRobot packs into observation.state)."""
    return [k for k, v in observation.items() if not isinstance(v, np.ndarray) or v.ndim == 0]


# dataset root -> (priority, recorder) of the recorder that attaches its log there.
_CLAIMS: dict[str, tuple[int, object]] = {}

TELEOP, ROBOT = 1, 0  # claim priorities


def attaching_recorder(root: str | Path) -> SteerRecorder | None:
    """The recorder whose log is attached to the dataset at ``root`` (None if none claims it)."""
    held = _CLAIMS.get(str(Path(root).resolve()))
    return None if held is None else held[1]


_NO_KEYS = KeyState()


class SteerRecorder:
    """Logs ticks for one dataset and attaches them when the runner is done (see module doc).

    ``root`` is the dataset ``--dataset.root`` (or ``--dataset.repo_id``) names, read from the
    arguments of a recording runner when not given; with none there is nothing to attach to and
    nothing is kept.
    ``action_dim`` (the width of ``steer.user_action``) may be set on ``log`` before the first tick.
    """

    def __init__(self, action_dim: int, root: str | None = None, priority: int = ROBOT) -> None:
        self.log = SteerLog(action_dim=action_dim)
        recording = runner_name() in RECORDING_RUNNERS
        self.root = root or (dataset_root_from_argv() if recording else None)
        # Without --dataset.root, LeRobot 0.7 writes to $HF_LEROBOT_HOME/<repo_id>_<date>_<time>
        # (DatasetRecordConfig.stamp_repo_id): found when the runner is done (see finish).
        self._stamped_since = time.time() if recording and not root and stamps_repo_id() else None
        self.priority = priority
        # The runner's live display (--display_data=true) shows the steer.* values as they are logged.
        self.display = display_mode()
        self.last_seq = -1  # the bus publication last logged (robots log one tick per observation)
        # Resolved once: the claim is looked up every control tick.
        self._key = str(Path(self.root).resolve()) if self.root else None
        if self._key:
            held = _CLAIMS.get(self._key)
            if held is None or priority >= held[0]:
                _CLAIMS[self._key] = (priority, self)
            # A resumed dataset is checked against the robot's features before anything connects:
            # take our added features off now; they are re-attached from the log on exit.
            strip_steering_features(self.root)

    @property
    def attaches(self) -> bool:
        held = _CLAIMS.get(self._key) if self._key else None
        return held is not None and held[1] is self

    def tick(self, observation: dict, extras: dict, keys=None, steering_input=None) -> None:
        """One control tick: the observation acted on, the robot's facts, and the steering read."""
        if not self.attaches:
            return
        self.log.append(
            state=np.array(
                [float(observation[k]) for k in observation_scalars(observation)], dtype=np.float32
            ),
            keys=keys if keys is not None else _NO_KEYS,
            cartesian=None if steering_input is None else steering_input.cartesian,
            user_action=None if steering_input is None else steering_input.action[0],
            is_success=bool(extras.get("is_success", False)),
            trial=int(extras.get("trial", -1)),
            environment_state=extras.get("environment_state"),
            level=0.0 if steering_input is None else float(getattr(steering_input, "level", 0.0)),
        )
        if self.display is not None:
            show_steering(self.log.entries[-1], self.display)

    def finish(self, who: str = "flowcontrol") -> dict | None:
        """Attach the log to the dataset (after the runner finalised it); None when not ours to attach."""
        if not self.attaches:
            return None
        _CLAIMS.pop(self._key, None)
        if self._stamped_since is not None and not (Path(self.root) / "meta" / "info.json").is_file():
            self.root = str(stamped_root(self.root, self._stamped_since) or self.root)
        try:
            report = attach_steering_log(self.root, self.log)
        except InputNotFoundError:
            logging.warning(f"{who}: no dataset at {self.root}; steering log not attached")
            return None
        print(f"{who}: steering features and success labels attached to {self.root} ({report})")
        # The run ended normally and its dataset is whole: the crash journal has served.
        shutil.rmtree(Path(self.root) / JOURNAL_DIR, ignore_errors=True)
        if runner_name() in ("lerobot-rollout", "lerobot_rollout") and _pushes_to_hub():
            # lerobot-rollout pushes when it finalises, before the robot disconnects.
            logging.warning(
                f"{who}: the Hub copy was pushed before the steering log was attached; push {self.root} "
                "again (or record with --dataset.push_to_hub=false and push once)"
            )
        return report


def show_steering(entry: dict, mode: str = "rerun") -> None:
    """One tick's ``steer.*`` values in LeRobot's live display, under the dataset's feature names
    (rerun), or beside the observation (foxglove, through LeRobot's own logger)."""
    values = {
        "steer.active": np.array([float(entry["active"])]),
        "steer.keys": np.array([float(entry["keys"])]),
        "steer.cartesian": np.asarray(entry["cartesian"], dtype=float),
        "steer.user_action": np.asarray(entry["user_action"], dtype=float),
        "steer.level": np.array([entry.get("level", 0.0)]),
    }
    if mode == "rerun":
        import rerun as rr

        for k, v in values.items():
            rr.log(k, rr.Scalars(v))
        _add_steering_view(list(values))
    else:
        from lerobot.utils.visualization_utils import log_visualization_data

        log_visualization_data(mode, observation=values)


_EXTENDED_BLUEPRINT = None


def _add_steering_view(paths: list[str]) -> None:
    """LeRobot's rerun display sends a blueprint listing only the observation, action and camera
    entities: add a "steering" time series to it, once it exists (its first logged frame)."""
    global _EXTENDED_BLUEPRINT
    from lerobot.utils import rerun_visualization

    sent = getattr(rerun_visualization.log_rerun_data, "blueprint", None)
    if sent is None or sent is _EXTENDED_BLUEPRINT:
        return
    import rerun as rr
    import rerun.blueprint as rrb

    views = [*sent.root_container.contents, rrb.TimeSeriesView(name="steering", contents=paths)]
    _EXTENDED_BLUEPRINT = rrb.Blueprint(rrb.Grid(*views))
    rerun_visualization.log_rerun_data.blueprint = _EXTENDED_BLUEPRINT
    rr.send_blueprint(_EXTENDED_BLUEPRINT)


def _pushes_to_hub() -> bool:
    return flag_values(("--dataset.push_to_hub",)).get("--dataset.push_to_hub", "true").lower() not in (
        "false",
        "0",
        "no",
    )


def dataset_root_from_argv(argv: list[str] | None = None) -> str | None:
    """The dataset root ``lerobot-record`` was given (``--dataset.root``, else its repo id's default)."""
    vals = flag_values(("--dataset.root", "--dataset.repo_id"), argv)
    if "--dataset.root" in vals:
        return vals["--dataset.root"]
    if "--dataset.repo_id" in vals:
        from lerobot.utils.constants import HF_LEROBOT_HOME

        return str(Path(HF_LEROBOT_HOME) / vals["--dataset.repo_id"])
    return None


def stamps_repo_id(argv: list[str] | None = None) -> bool:
    """Whether the runner appends a date-time tag to ``--dataset.repo_id`` (a new dataset, no
    ``--dataset.root``, no ``--dataset.no_stamp``)."""
    vals = flag_values(("--dataset.root", "--dataset.no_stamp", "--resume"), argv)
    on = ("true", "1", "yes")
    return (
        "--dataset.root" not in vals
        and vals.get("--dataset.no_stamp", "false").lower() not in on
        and vals.get("--resume", "false").lower() not in on
    )


def stamped_root(root: str | Path, since: float) -> Path | None:
    """The newest ``<root>_YYYYmmdd_HHMMSS`` dataset created since ``since`` (epoch seconds): where
    LeRobot 0.7 wrote a dataset whose ``--dataset.repo_id`` it stamped; None if there is none."""
    root = Path(root)
    found = [
        p
        for p in root.parent.glob(f"{root.name}_" + "[0-9]" * 8 + "_" + "[0-9]" * 6)
        if (p / "meta" / "info.json").is_file() and p.stat().st_mtime >= since - 1
    ]
    return max(found, key=lambda p: p.name, default=None)


def _load(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = json.loads((root / "meta" / "info.json").read_text())
    return LeRobotDataset(f"local/{root.name}", root=root, video_backend="pyav"), info


def _has_frames(root: Path) -> bool:
    """Whether the dataset has saved episodes with data on disk (a run that failed before its first
    ``save_episode`` leaves only ``info.json``; LeRobotDataset would then look for it on the Hub)."""
    info = json.loads((root / "meta" / "info.json").read_text())
    return info.get("total_episodes", 0) > 0 and any((root / "data").glob("*/*.parquet"))


def episode_stats_of(root: str | Path, keys: list[str]) -> list[tuple[int, dict[str, dict[str, np.ndarray]]]]:
    """``(episode_index, stats)`` of ``keys`` for each episode, computed from the stored frames with
    LeRobot's ``compute_episode_stats`` on the arrays its writer hands it: a ``shape (1,)`` feature
    as one value per frame (``(N,)``), wider ones as ``(N, D)``."""
    import pandas as pd
    from lerobot.datasets.compute_stats import compute_episode_stats

    root = Path(root)
    features = json.loads((root / "meta" / "info.json").read_text())["features"]
    # All files at once, in their order: an episode's frames are taken whole wherever they are stored.
    df = pd.concat(
        [
            pd.read_parquet(p, columns=["episode_index", *keys])
            for p in sorted((root / "data").glob("*/*.parquet"))
        ],
        ignore_index=True,
    )
    out = []
    for ep in sorted(df["episode_index"].unique()):
        rows = df[df["episode_index"] == ep]
        data = {}
        for k in keys:
            values = rows[k].to_numpy()
            data[k] = np.stack(values) if hasattr(values[0], "__len__") else np.asarray(values)
        out.append((int(ep), compute_episode_stats(data, {k: features[k] for k in keys})))
    return out


def write_feature_stats(root: str | Path, keys: list[str]) -> None:
    """Write ``keys``' stats as LeRobot stores a recorded feature's: per episode, as the
    ``stats/<feature>/<stat>`` columns of ``meta/episodes`` (what ``LeRobotDatasetMetadata.save_episode``
    writes), and globally in ``meta/stats.json`` (``aggregate_stats`` of the episodes' stats, which is
    what the writer's running aggregate gives). ``modify_features`` copies neither for added features,
    and a policy trained on the dataset normalises with these."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.io_utils import load_stats, write_stats

    root = Path(root)
    if not keys:
        return
    per_episode = dict(episode_stats_of(root, keys))
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        table = pq.read_table(path)
        stale = [c for c in table.column_names if any(c.startswith(f"stats/{k}/") for k in keys)]
        table = table.drop(stale)
        episodes = table.column("episode_index").to_pylist()
        for k in keys:
            for stat in per_episode[episodes[0]][k]:
                # As LeRobot's metadata writer serialises them: each array as a list.
                column = [per_episode[ep][k][stat].tolist() for ep in episodes]
                table = table.append_column(f"stats/{k}/{stat}", pa.array(column))
        pq.write_table(table, path, compression="snappy", use_dictionary=True)
    stats = load_stats(root) or {}
    stats.update(aggregate_stats(list(per_episode.values())))
    write_stats(stats, root)


def _rewrite(root: Path, add: dict | None, remove: list[str] | None) -> None:
    from lerobot.datasets.dataset_tools import modify_features

    ds, _ = _load(root)
    tmp = root.with_name(root.name + ".flowcontrol_tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    keep = [f for f in (LOG_FILE, EPISODES_FILE) if (root / f).exists()]
    modify_features(
        ds, add_features=add, remove_features=remove or None, output_dir=tmp, repo_id=f"local/{root.name}"
    )
    # modify_features keeps the stats of the features it copies and writes none for those it adds.
    write_feature_stats(tmp, list(add or ()))
    for f in keep:
        (tmp / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / f, tmp / f)
    old = root.with_name(root.name + ".flowcontrol_old")
    root.rename(old)
    tmp.rename(root)
    shutil.rmtree(old)


def strip_steering_features(root: str | Path) -> bool:
    """Remove the attached features (before ``lerobot-record --resume`` checks the dataset)."""
    root = Path(root)
    info_file = root / "meta" / "info.json"
    if not info_file.is_file():
        return False
    present = [
        k
        for k in (*ADDED_FEATURES, ENV_STATE)
        if k in json.loads(info_file.read_text())["features"]
        and (k != ENV_STATE or (root / LOG_FILE).is_file())
    ]
    if not present:
        return False
    _rewrite(root, None, present)
    return True


def _align(frame_states: np.ndarray, log_states: np.ndarray) -> np.ndarray:
    """For each frame, the index of its tick in the log (-1 if none): greedy in-order exact match."""
    idx = np.full(len(frame_states), -1)
    j = 0
    for i, s in enumerate(frame_states):
        k = j
        while k < len(log_states) and not np.array_equal(log_states[k], s):
            k += 1
        if k < len(log_states):
            idx[i] = k
            j = k + 1
    return idx


def attach_steering_log(root: str | Path, log: SteerLog) -> dict:
    """Append ``log`` to the dataset's steering log and attach the features and labels (see module doc)."""
    root = Path(root)
    if not (root / "meta" / "info.json").is_file():
        raise InputNotFoundError(root)
    log_path = root / LOG_FILE
    with log_path.open("a") as fh:
        for e in log.entries:
            fh.write(json.dumps(e) + "\n")
    entries = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
    if not _has_frames(root):
        return {"frames": 0, "episodes": 0}
    ds, info = _load(root)
    n = ds.num_frames
    if n == 0:
        return {"frames": 0, "episodes": 0}
    hf = ds.hf_dataset
    states = np.stack([np.asarray(s, dtype=np.float32) for s in hf["observation.state"]])
    episodes = np.asarray(hf["episode_index"]).reshape(-1)
    log_states = np.asarray([e["state"] for e in entries], dtype=np.float32).reshape(len(entries), -1)
    idx = _align(states, log_states) if len(entries) else np.full(n, -1)

    def col(key, default, dtype):
        # .get: a log written before a field existed (an older session of a resumed dataset)
        return np.asarray([entries[k].get(key, default) if k >= 0 else default for k in idx], dtype=dtype)

    active = col("active", False, bool)[:, None]
    keys = col("keys", 0, np.int64)[:, None]
    cart = col("cartesian", [0.0] * 3, np.float32)
    width = log.action_dim
    user = col("user_action", [0.0] * width, np.float32)
    level = col("level", 0.0, np.float32)[:, None]
    sim_success = col("is_success", False, bool)
    marks = [entries[k]["mark"] if k >= 0 else None for k in idx]
    success = sim_success.copy()
    records = []
    for ep in np.unique(episodes):
        rows = np.flatnonzero(episodes == ep)
        ep_marks = [(r, marks[r]) for r in rows if marks[r] is not None]
        if ep_marks:
            r0, label = ep_marks[-1]
            success[rows] = False
            if label:
                success[rows[rows >= r0]] = True
            source, ok = "keys", bool(label)
        else:
            source, ok = "sim", bool(sim_success[rows].any())
        trials = sorted({entries[k]["trial"] for k in idx[rows] if k >= 0})
        records.append(
            {
                "episode_index": int(ep),
                "success": ok,
                "label_source": source,
                "frames": int(len(rows)),
                "steered_frames": int(active[rows].sum()),
                "trials": trials,
            }
        )
    present = [k for k in (*ADDED_FEATURES, ENV_STATE) if k in info["features"]]
    specs = added_features(width)
    add = {
        "steer.active": (active, specs["steer.active"]),
        "steer.keys": (keys, specs["steer.keys"]),
        "steer.cartesian": (cart, specs["steer.cartesian"]),
        "steer.user_action": (user, specs["steer.user_action"]),
        "steer.level": (level, specs["steer.level"]),
        "next.success": (success[:, None], specs["next.success"]),
    }
    env_rows = [entries[k].get("environment_state") if k >= 0 else None for k in idx]
    env_width = next((len(e) for e in env_rows if e is not None), 0)
    if env_width:
        env = np.asarray([e if e is not None else [0.0] * env_width for e in env_rows], dtype=np.float32)
        add[ENV_STATE] = (env, {"dtype": "float32", "shape": (env_width,), "names": None})
    (root / EPISODES_FILE).write_text("".join(json.dumps(r) + "\n" for r in records))
    _rewrite(root, add, present)
    return {
        "frames": int(n),
        "matched": int((idx >= 0).sum()),
        "episodes": len(records),
        "successful": sum(r["success"] for r in records),
    }
