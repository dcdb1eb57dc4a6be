"""``lerobot-flowcontrol recover ROOT``: a valid LeRobotDataset of the episodes a killed
``lerobot-record`` had saved, from the episode journal (:mod:`lerobot_flowcontrol.data.journal`)
and what LeRobot left complete on disk.

After a ``kill -9`` LeRobot leaves ``meta/info.json``, ``meta/stats.json``, ``meta/tasks.parquet``
and the saved episodes' videos complete; the data file of the session has no footer and the
episodes' metadata rows of the session were never written. The recovered dataset is built
beside ``ROOT`` with LeRobot's own metadata writer (``LeRobotDatasetMetadata.save_episode``):

- every saved episode is taken from a readable data file with its metadata row (earlier sessions
  of a resumed dataset), else from the journal (its frames, the task it was recorded for,
  ``timestamp = frame_index / fps`` as LeRobot stamps them);
- the videos are LeRobot's own files, linked unchanged, each journalled episode placed after the
  one before it, as LeRobot's writer concatenates them;
- ``meta/info.json``, ``meta/stats.json`` (LeRobot's running aggregate at the last save) and
  ``meta/tasks.parquet`` are LeRobot's; a journalled episode's per-episode camera stats are
  computed on its decoded video frames (LeRobot's own were taken on the PNGs it deleted);
- the steering log of the journalled episodes is attached (``steer.*``, ``next.success``,
  ``meta/flowcontrol_episodes.jsonl``) as at the end of a normal run.

``ROOT`` is then moved aside to ``ROOT.crashed`` (the unsaved episode's frames and the unreadable
data file stay there, nothing is deleted) and the recovered dataset takes its place, ready for
``lerobot-record --resume=true``.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_flowcontrol.core.errors import InputNotFoundError, InvalidInputError

from .journal import read_journal
from .steer_log import EPISODES_FILE, JOURNAL_DIR, LOG_FILE, SteerLog, attach_steering_log


@dataclass
class RecoveryReport:
    root: Path
    aside: Path | None
    episodes: int = 0
    frames: int = 0
    from_journal: list[int] = field(default_factory=list)
    kept: list[int] = field(default_factory=list)
    steering: dict | None = None
    seconds: float = 0.0

    def summary(self) -> str:
        steer = f"; steering attached ({self.steering})" if self.steering else ""
        return (
            f"{self.episodes} episodes, {self.frames} frames recovered in {self.root} "
            f"({len(self.from_journal)} from the journal, {len(self.kept)} from readable files){steer}; "
            f"the crashed files are kept in {self.aside} (delete it once the dataset is checked) "
            f"[{self.seconds:.1f} s]"
        )


def _readable_table(path: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path)
    except (pa.ArrowInvalid, OSError):
        return None


def _episode_rows(root: Path) -> dict[int, dict]:
    rows = {}
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        table = _readable_table(path)
        for row in [] if table is None else table.to_pylist():
            rows[int(row["episode_index"])] = row
    return rows


def _readable_frames(root: Path, info: dict, rows: dict[int, dict]) -> dict[int, object]:
    """The frames (a pandas DataFrame each) of the episodes whose data file reads back whole."""
    out = {}
    cache: dict[Path, object] = {}
    for ep, row in rows.items():
        path = root / info["data_path"].format(
            chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
        )
        if path not in cache:
            table = _readable_table(path) if path.is_file() else None
            cache[path] = None if table is None else table.to_pandas()
        df = cache[path]
        if df is None:
            continue
        frames = df[df["episode_index"] == ep]
        if len(frames) == row["length"]:
            out[ep] = frames.reset_index(drop=True)
    return out


def _columns_from_journal(record: dict, info: dict, task_index: int, start: int) -> dict[str, np.ndarray]:
    features = info["features"]
    n = len(record["state"])
    cols: dict[str, np.ndarray] = {}
    for key, source, names in (
        ("observation.state", record["state"], record["state_names"]),
        ("action", record["action"], record["action_names"]),
    ):
        if key not in features:
            continue
        wanted = features[key]["names"]
        missing = [w for w in wanted if w not in names]
        if missing:
            raise InvalidInputError(
                f"episode {record['episode_index']}: the journal has no {missing} of {key}; it was written "
                "by another robot than the dataset's"
            )
        cols[key] = np.asarray(source, dtype=np.float32)[:, [names.index(w) for w in wanted]]
    cols["timestamp"] = (np.arange(n) / info["fps"]).astype(np.float32)
    cols["frame_index"] = np.arange(n, dtype=np.int64)
    cols["episode_index"] = np.full(n, record["episode_index"], dtype=np.int64)
    cols["index"] = np.arange(start, start + n, dtype=np.int64)
    cols["task_index"] = np.full(n, task_index, dtype=np.int64)
    uncovered = [
        k
        for k, ft in features.items()
        if k not in cols and ft["dtype"] not in ("video", "string", "language")
    ]
    if uncovered:
        raise InvalidInputError(
            f"episode {record['episode_index']}: the journal holds no {uncovered} (only the robot's "
            "observation.state and action); this dataset cannot be recovered from it"
        )
    return cols


def _columns_from_frames(frames, info: dict) -> dict[str, np.ndarray]:
    cols = {}
    for key, ft in info["features"].items():
        if ft["dtype"] in ("video",) or key not in frames:
            continue
        values = frames[key].to_numpy()
        cols[key] = np.stack(values) if len(values) and hasattr(values[0], "__len__") else np.asarray(values)
    return cols


def _stats_from_row(row: dict) -> dict[str, dict[str, np.ndarray]]:
    stats: dict[str, dict[str, np.ndarray]] = {}
    for key, value in row.items():
        if key.startswith("stats/"):
            _, feature, stat = key.split("/", 2)
            stats.setdefault(feature, {})[stat] = np.asarray(value)
    return stats


def _video_stats(path: Path, from_ts: float, n: int, fps: int, is_depth: bool) -> dict[str, np.ndarray]:
    """An episode's camera stats as LeRobot computes them (``compute_episode_stats``: the same
    sampled frames, downsampled, per channel, in [0, 1]), on its decoded video frames."""
    from lerobot.datasets.compute_stats import (
        DEFAULT_QUANTILES,
        auto_downsample_height_width,
        get_feature_stats,
        sample_indices,
    )
    from lerobot.datasets.video_utils import decode_video_frames

    idx = sample_indices(n)
    frames = decode_video_frames(
        path, [from_ts + i / fps for i in idx], tolerance_s=0.5 / fps, backend="pyav", return_uint8=True
    ).numpy()
    images = np.stack([auto_downsample_height_width(f) for f in frames])
    stats = get_feature_stats(images, axis=(0, 2, 3), keepdims=True, quantile_list=DEFAULT_QUANTILES)
    stats["count"] = np.array([n])
    factor = 1.0 if is_depth else 255.0
    return {k: v if k == "count" else np.squeeze(v / factor, axis=0) for k, v in stats.items()}


def _video_duration(path: Path) -> float:
    from lerobot.datasets.video_utils import get_video_duration_in_s

    return get_video_duration_in_s(path)


def recover(root: str | Path) -> RecoveryReport:
    """Rebuild the dataset at ``root`` after a crash of the recording process (see module doc)."""
    import datasets
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import compute_episode_stats
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.feature_utils import get_hf_features_from_features
    from lerobot.datasets.io_utils import load_tasks
    from lerobot.datasets.utils import update_chunk_file_indices

    t0 = time.perf_counter()
    root = Path(root)
    info_file = root / "meta" / "info.json"
    if not info_file.is_file():
        raise InputNotFoundError(f"{root} is not a LeRobot dataset (no meta/info.json)")
    journal = read_journal(root)
    if not (root / JOURNAL_DIR).is_dir():
        raise InvalidInputError(
            f"{root} has no crash journal ({JOURNAL_DIR}): it was not recorded by a plugin robot under "
            "lerobot-record, or its recording ended normally and there is nothing to recover"
        )
    info = json.loads(info_file.read_text())
    # As LeRobot loads them: shapes as tuples (a (1,) feature is then stored as a scalar column).
    info["features"] = {k: {**ft, "shape": tuple(ft["shape"])} for k, ft in info["features"].items()}
    features, fps, total = info["features"], int(info["fps"]), int(info["total_episodes"])
    video_keys = [k for k, ft in features.items() if ft["dtype"] == "video"]
    image_keys = [k for k, ft in features.items() if ft["dtype"] == "image"]
    rows = _episode_rows(root)
    readable = _readable_frames(root, info, rows)
    missing = [ep for ep in range(total) if ep not in readable and ep not in journal]
    if missing:
        raise InvalidInputError(
            f"{root}: episodes {missing} of the {total} saved are neither in a readable data file nor in the "
            "journal (recorded by a robot that is not the plugin's, or under another runner than "
            "lerobot-record?); nothing was changed"
        )
    from_journal = [ep for ep in range(total) if ep not in readable]
    if image_keys and from_journal:
        raise InvalidInputError(
            f"{root} was recorded with --dataset.video=false: the camera frames {image_keys} of episodes "
            f"{from_journal} were only in the unreadable data file; nothing was changed (record with "
            "videos, LeRobot's default, for crash-safe camera episodes)"
        )
    tasks = load_tasks(root)

    out = root.with_name(root.name + ".recovering")
    if out.exists():
        shutil.rmtree(out)
    meta = LeRobotDatasetMetadata.create(
        repo_id=f"local/{root.name}",
        fps=fps,
        features=features,  # LeRobot's own default columns among them: create() sets those anyway
        robot_type=info.get("robot_type"),
        root=out,
        use_videos=bool(video_keys),
        chunks_size=info.get("chunks_size"),
        data_files_size_in_mb=info.get("data_files_size_in_mb"),
        video_files_size_in_mb=info.get("video_files_size_in_mb"),
    )
    hf_features = get_hf_features_from_features(features)
    data_path = out / info["data_path"].format(chunk_index=0, file_index=0)
    data_path.parent.mkdir(parents=True, exist_ok=True)
    writer = None
    start = 0
    previous_video: dict[str, tuple[int, int, float]] = {}  # key -> (chunk, file, to_timestamp)
    durations: dict[Path, float] = {}
    steer_entries: list[dict] = []
    action_dim = None
    try:
        for ep in range(total):
            if ep in readable:
                row = rows[ep]
                cols = _columns_from_frames(readable[ep], info)
                ep_tasks = list(row["tasks"])
                stats = _stats_from_row(row)
            else:
                record = journal[ep]
                task = record["task"]
                if task is None and len(tasks) == 1:
                    task = str(tasks.index[0])  # --dataset.single_task came from a --config_path file
                if task not in tasks.index:
                    raise InvalidInputError(
                        f"episode {ep}: its task {task!r} is not one of meta/tasks.parquet's {list(tasks.index)}; "
                        "nothing was changed"
                    )
                cols = _columns_from_journal(record, info, int(tasks.loc[task, "task_index"]), start)
                ep_tasks = [task]
                stats = compute_episode_stats(dict(cols), {k: features[k] for k in cols})
                steer_entries += record["steer_log"]
                action_dim = record["steer_action_dim"] or action_dim
            n = len(cols["frame_index"])
            cols["index"] = np.arange(start, start + n, dtype=np.int64)
            table = datasets.Dataset.from_dict(
                {k: cols[k] for k in hf_features}, features=hf_features, split="train"
            ).with_format("arrow")[:]
            if writer is None:
                writer = pq.ParquetWriter(
                    data_path, schema=table.schema, compression="snappy", use_dictionary=True
                )
            writer.write_table(table, row_group_size=table.num_rows or None)
            episode_meta = {
                "data/chunk_index": 0,
                "data/file_index": 0,
                "dataset_from_index": start,
                "dataset_to_index": start + n,
            }
            for key in video_keys:
                if ep in readable:
                    row = rows[ep]
                    place = (
                        row[f"videos/{key}/chunk_index"],
                        row[f"videos/{key}/file_index"],
                        row[f"videos/{key}/from_timestamp"],
                        row[f"videos/{key}/to_timestamp"],
                    )
                else:
                    chunk, file, to_ts = previous_video.get(key, (0, 0, 0.0))
                    path = root / info["video_path"].format(video_key=key, chunk_index=chunk, file_index=file)
                    if path not in durations:
                        durations[path] = _video_duration(path) if path.is_file() else 0.0
                    if to_ts + n / fps > durations[path] + 0.5 / fps:
                        # LeRobot's writer started the next file with this episode.
                        chunk, file = update_chunk_file_indices(chunk, file, info["chunks_size"])
                        to_ts = 0.0
                        path = root / info["video_path"].format(
                            video_key=key, chunk_index=chunk, file_index=file
                        )
                        if not path.is_file():
                            raise InvalidInputError(
                                f"episode {ep}: no video of {key} holds its frames (recorded with "
                                "--dataset.video_encoding_batch_size > 1, its frames are still PNGs under "
                                f"{root / 'images' / key}); nothing was changed: recover a copy without its last "
                                "episodes' journal files, or encode those frames first"
                            )
                        durations[path] = _video_duration(path)
                    place = (chunk, file, to_ts, to_ts + n / fps)
                    stats[key] = _video_stats(
                        path, to_ts, n, fps, bool(features[key].get("info", {}).get("video.is_depth_map"))
                    )
                previous_video[key] = (place[0], place[1], place[3])
                episode_meta.update(
                    {
                        f"videos/{key}/chunk_index": place[0],
                        f"videos/{key}/file_index": place[1],
                        f"videos/{key}/from_timestamp": place[2],
                        f"videos/{key}/to_timestamp": place[3],
                    }
                )
            meta.save_episode_tasks(ep_tasks)
            meta.save_episode(ep, n, ep_tasks, stats, episode_meta)
            start += n
        meta.finalize()
    except BaseException:
        if writer is not None:
            writer.close()
            writer = None
        shutil.rmtree(out, ignore_errors=True)  # ROOT itself was not touched
        raise
    finally:
        if writer is not None:
            writer.close()
    if start != int(info["total_frames"]):
        raise InvalidInputError(
            f"{root}: meta/info.json counts {info['total_frames']} frames, the saved episodes have {start}; "
            f"nothing was changed (the rebuilt copy is in {out})"
        )
    # LeRobot's own files, written at the last save: its info (codec details), tasks and the running
    # stats aggregate (taken on the frames it recorded).
    for rel in ("meta/info.json", "meta/stats.json", "meta/tasks.parquet", LOG_FILE, EPISODES_FILE):
        if (root / rel).is_file():
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / rel, out / rel)
    for src in sorted((root / "videos").rglob("*.mp4")) if (root / "videos").is_dir() else []:
        dst = out / src.relative_to(root)
        dst.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)

    aside = root.with_name(root.name + ".crashed")
    if aside.exists():
        aside = root.with_name(f"{root.name}.crashed-{time.strftime('%Y%m%d_%H%M%S')}")
    root.rename(aside)
    out.rename(root)
    report = RecoveryReport(
        root=root,
        aside=aside,
        episodes=total,
        frames=start,
        from_journal=from_journal,
        kept=sorted(readable),
    )
    if steer_entries or (root / LOG_FILE).is_file():
        # Also when every episode was readable: the session's start took the attached features off.
        width = action_dim or int(features["action"]["shape"][0])
        report.steering = attach_steering_log(root, SteerLog(action_dim=width, entries=steer_entries))
    report.seconds = time.perf_counter() - t0
    return report
