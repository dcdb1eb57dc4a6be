"""The check that a dataset's stats for some features are what LeRobot itself computes and stores.

Shared by the unit test of the steering log and the end-to-end recording tests. The reference is
LeRobot's own code on the frames as ``LeRobotDataset`` serves them, never the plugin's: per episode
``compute_episode_stats`` on the episode's column, and globally ``dataset_tools.recompute_stats``
(which reads the stored frames again) on a copy of the dataset.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd

STAT_NAMES = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")


def _stored_episode_stats(root: Path, key: str) -> dict[int, dict[str, np.ndarray]]:
    """The ``stats/<key>/<stat>`` columns of ``meta/episodes``, per episode index."""
    out = {}
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        df = pd.read_parquet(path)
        missing = [f"stats/{key}/{s}" for s in STAT_NAMES if f"stats/{key}/{s}" not in df.columns]
        assert not missing, f"{path}: no per-episode stats columns {missing}"
        for _, row in df.iterrows():
            out[int(row["episode_index"])] = {s: np.asarray(row[f"stats/{key}/{s}"]) for s in STAT_NAMES}
    return out


def assert_stats_as_lerobot_computes(root: str | Path, keys: list[str], tmp: str | Path) -> None:
    """``keys``' stats in ``meta/stats.json`` and per episode are LeRobot's for their stored frames.

    ``tmp``: a scratch directory for the copy that ``recompute_stats`` rewrites."""
    from lerobot.datasets.compute_stats import compute_episode_stats
    from lerobot.datasets.dataset_tools import recompute_stats
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, tmp = Path(root), Path(tmp)
    ds = LeRobotDataset(f"local/{root.name}", root=root, video_backend="pyav")
    assert ds.meta.stats is not None
    absent = [k for k in keys if k not in ds.meta.stats]
    assert not absent, f"features in the data but not in meta/stats.json: {absent}"
    hf = ds.hf_dataset.with_format("numpy")
    for key in keys:
        feature = ds.meta.features[key]
        stored = _stored_episode_stats(root, key)
        assert sorted(stored) == list(range(ds.meta.total_episodes)), key
        for ep in range(ds.meta.total_episodes):
            lo = ds.meta.episodes[ep]["dataset_from_index"]
            hi = ds.meta.episodes[ep]["dataset_to_index"]
            column = np.asarray(hf[lo:hi][key])
            # LeRobot's writer hands a shape (1,) feature to compute_episode_stats as (N,).
            if tuple(feature["shape"]) == (1,):
                column = column.reshape(-1)
            ref = compute_episode_stats({key: column}, {key: feature})[key]
            for stat in STAT_NAMES:
                np.testing.assert_allclose(
                    stored[ep][stat].astype(float), ref[stat], rtol=1e-6, atol=1e-9, err_msg=(key, ep, stat)
                )
        width = int(np.prod(feature["shape"]))
        for stat in STAT_NAMES:
            want = (1,) if stat == "count" else (width,)
            assert ds.meta.stats[key][stat].shape == want, (key, stat, ds.meta.stats[key][stat].shape)

    copy = tmp / f"{root.name}_recomputed"
    shutil.copytree(root, copy)
    recomputed = recompute_stats(LeRobotDataset(f"local/{copy.name}", root=copy, video_backend="pyav"))
    for key in keys:
        for stat in STAT_NAMES:
            np.testing.assert_allclose(
                ds.meta.stats[key][stat].astype(float),
                recomputed.meta.stats[key][stat].astype(float),
                rtol=1e-6,
                atol=1e-9,
                err_msg=(key, stat),
            )
