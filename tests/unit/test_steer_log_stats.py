"""The features the steering log attaches get LeRobot's stats, global and per episode, so that a policy
trained on a steered dataset can normalise them (``lerobot-doctor``: "Features in data but not in
stats.json")."""

from __future__ import annotations

import json

import numpy as np
from lerobot_stats_check import assert_stats_as_lerobot_computes

from lerobot_flowcontrol.data.steer_log import (
    ADDED_FEATURES,
    ENV_STATE,
    SteerLog,
    attach_steering_log,
    strip_steering_features,
)
from lerobot_flowcontrol.teleop.keymaps import KeyState

ACTION_DIM, STATE_DIM, ENV_DIM = 4, 5, 6
ATTACHED = [*ADDED_FEATURES, ENV_STATE]


def _record(root, lengths, seed=0):
    """A real LeRobotDataset of ``lengths`` episodes, and a steering log of its ticks (with reset ticks
    between episodes that were not recorded, as in lerobot-record)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.state": {"dtype": "float32", "shape": (STATE_DIM,), "names": None},
        "action": {"dtype": "float32", "shape": (ACTION_DIM,), "names": None},
    }
    ds = LeRobotDataset.create(
        repo_id="local/steered", fps=15, features=features, root=root, use_videos=False
    )
    rng = np.random.default_rng(seed)
    log = SteerLog(action_dim=ACTION_DIM)
    for ep, n in enumerate(lengths):
        for t in range(n):
            state = rng.uniform(-1, 1, STATE_DIM).astype(np.float32)
            ds.add_frame(
                {
                    "observation.state": state,
                    "action": rng.normal(size=ACTION_DIM).astype(np.float32),
                    "task": "x",
                }
            )
            held = frozenset({"left", "up"} if t % 3 else set()) | ({"mark_success"} if t == n - 1 else set())
            log.append(
                state=state,
                keys=KeyState(held),
                cartesian=rng.normal(size=3) if t % 3 else None,
                user_action=rng.normal(size=ACTION_DIM) if t % 3 else None,
                is_success=t > n // 2,
                trial=ep,
                environment_state=rng.normal(size=ENV_DIM),
            )
        ds.save_episode()
        for _ in range(3):  # reset ticks: logged, never recorded
            log.append(
                state=rng.uniform(-1, 1, STATE_DIM),
                keys=KeyState(),
                cartesian=None,
                user_action=None,
                is_success=False,
            )
    ds.finalize()
    return log


def test_attached_features_get_lerobots_stats(tmp_path):
    root = tmp_path / "steered"
    log = _record(root, lengths=(7, 12, 9))
    before = json.loads((root / "meta" / "stats.json").read_text())
    report = attach_steering_log(root, log)
    assert report["matched"] == report["frames"] == 28

    assert_stats_as_lerobot_computes(root, ATTACHED, tmp_path)
    after = json.loads((root / "meta" / "stats.json").read_text())
    # The recorded features' stats are LeRobot's own, left as they were.
    assert {k: after[k] for k in before} == before
    # Not vacuous: the steered columns vary, so a wrong slice or a missing episode would show.
    assert 0 < after["steer.active"]["mean"][0] < 1 and after["steer.cartesian"]["std"][0] > 0
    assert after["steer.active"]["count"] == [28]


def test_stats_follow_a_strip_and_a_reattach(tmp_path):
    """``--resume``: the features come off (their stats with them) and go back on with the new episodes'."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "steered"
    log = _record(root, lengths=(6, 8))
    attach_steering_log(root, log)
    assert strip_steering_features(root)
    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert not set(ATTACHED) & set(stats)
    ds = LeRobotDataset("local/steered", root=root)
    # LeRobot takes the stripped dataset as one it recorded itself: no stale per-episode columns.
    import pandas as pd

    (episodes_file,) = (root / "meta" / "episodes").glob("*/*.parquet")
    assert not [c for c in pd.read_parquet(episodes_file).columns if c.startswith("stats/steer.")]
    assert ds.num_episodes == 2
    # Re-attached (the log file already holds the ticks): the stats are back, and right.
    attach_steering_log(root, SteerLog(action_dim=ACTION_DIM))
    assert_stats_as_lerobot_computes(root, ATTACHED, tmp_path)
