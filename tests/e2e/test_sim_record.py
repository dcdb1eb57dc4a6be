"""``lerobot-flowcontrol record-sim`` against the real ``lerobot-record``: one schema, one set of labels,
the same frames, faster than real time."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from lerobot_flowcontrol.checkpoints import checkpoint_path
from lerobot_flowcontrol.embodiment import PANDA

BIN = Path(sys.executable).parent
SECONDS = 2


def _args(
    root: Path,
    name: str,
    episodes: int = 2,
    seconds: float = SECONDS,
    keys: str = "operator:average,target=left,seed=7",
) -> list[str]:
    policy = checkpoint_path("two_block")
    return [
        "--robot.type=flowcontrol_panda_sim",
        "--robot.task=two_block",
        "--robot.camera_names=[scene]",
        "--robot.image_size=32",
        "--robot.seed=7",
        "--teleop.type=flowcontrol_keyboard",
        f"--teleop.policy_path={policy}",
        f"--teleop.key_source={keys}",
        f"--dataset.repo_id=local/{name}",
        f"--dataset.root={root}",
        f"--dataset.num_episodes={episodes}",
        f"--dataset.episode_time_s={seconds}",
        "--dataset.reset_time_s=0",
        "--dataset.single_task=flow control",
        "--dataset.push_to_hub=false",
        "--dataset.video=false",
        "--play_sounds=false",
        f"--dataset.fps={PANDA.control_hz}",
        "--display_data=false",
    ]


RECORD_SIM = ("lerobot-flowcontrol", "record-sim")


def _run(cli: tuple[str, ...], argv: list[str], cli_env, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(BIN / cli[0]), *cli[1:], *argv],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=cwd,
    )


def _labels(root: Path) -> list[dict]:
    return [json.loads(x) for x in (root / "meta" / "flowcontrol_episodes.jsonl").read_text().splitlines()]


def _frames(root: Path, name: str, episode: int, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(f"local/{name}", root=root, episodes=[episode])
    return {k: np.stack([ds[i][k].numpy() for i in range(ds.num_frames)]) for k in keys}


def test_record_sim_writes_what_lerobot_record_writes(cli_env, tmp_path):
    """The same arguments through both: identical features, fps and robot type; the same labels per
    episode; record-sim's episodes have exactly episode_time_s * fps frames, and the frames
    lerobot-record got in real time are the same frames (same seeds, same policy noise)."""
    sim, real = tmp_path / "sim", tmp_path / "real"
    for cli, root in ((RECORD_SIM, sim), (("lerobot-record",), real)):
        r = _run(cli, _args(root, root.name), cli_env, tmp_path)
        assert r.returncode == 0, r.stderr[-3000:]

    info_sim, info_real = (json.loads((d / "meta" / "info.json").read_text()) for d in (sim, real))
    assert info_sim["features"] == info_real["features"]
    assert "observation.images.scene" in info_sim["features"] and "steer.active" in info_sim["features"]
    for k in ("fps", "robot_type", "total_episodes", "codebase_version"):
        assert info_sim[k] == info_real[k], k

    labels_sim, labels_real = _labels(sim), _labels(real)
    frames = SECONDS * PANDA.control_hz
    assert [x["frames"] for x in labels_sim] == [frames, frames]
    # lerobot-record keeps the clock: on a busy machine it gets fewer frames, never more.
    assert all(0 < x["frames"] <= frames for x in labels_real)
    for s, t in zip(labels_sim, labels_real, strict=True):
        assert (s["success"], s["label_source"], s["trials"]) == (
            t["success"],
            t["label_source"],
            t["trials"],
        )

    keys = ("action", "observation.state", "observation.images.scene", "steer.user_action")
    a, b = _frames(sim, "sim", 0, keys), _frames(real, "real", 0, keys)
    n = len(b["action"])
    for k in keys:
        np.testing.assert_allclose(a[k][:n], b[k], atol=1e-6, err_msg=k)
    # The operator steers in these frames: the comparison covers steered actions too.
    assert np.abs(a["steer.user_action"][:n]).sum() > 0


def test_record_sim_ends_after_success_and_refuses_real_robots(cli_env, tmp_path):
    root = tmp_path / "sim"
    r = _run(
        RECORD_SIM,
        [
            "--end_after_success_s=0.5",
            # Scripted keys mark nothing: the labels are the sim's success test, frame by frame.
            *_args(root, "sim", episodes=1, seconds=20, keys="scripted:left_arrow@0.2-1.5"),
        ],
        cli_env,
        tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    (label,) = _labels(root)
    assert label["success"] and label["label_source"] == "sim"
    assert label["frames"] < 20 * PANDA.control_hz  # well before the 20 s budget
    success = _frames(root, "sim", 0, ("next.success",))["next.success"].astype(bool).ravel()
    # Half a second of observed success at 15 Hz: the last 8 frames, and only those.
    assert success[-8:].all() and int(success.sum()) == 8

    # Refused before anything connects or is created, each with what to use instead.
    args = _args(tmp_path / "x", "x")
    refusals = {
        "not simulated": [a.replace("flowcontrol_panda_sim", "so101_follower") for a in args],
        "a person cannot steer": [*args, "--teleop.key_source=terminal"],
        "seconds > 0": ["--end_after_success_s=0", *args],
    }
    for message, argv in refusals.items():
        bad = _run(RECORD_SIM, argv, cli_env, tmp_path)
        assert bad.returncode == 1 and message in bad.stderr, (message, bad.stderr[-2000:])
        assert not (tmp_path / "x").exists()
