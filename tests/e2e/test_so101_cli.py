"""The SO-101 through LeRobot's own CLIs: lerobot-record on the arm's interface, lerobot-eval on the env."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from lerobot_flowcontrol.checkpoints import checkpoint_path

BIN = Path(sys.executable).parent


def test_lerobot_record_through_the_tap_on_a_stand_in_so101_follower(cli_env, tmp_path):
    """The real arm's path (``flowcontrol_tap`` around an ``so101_follower``-featured robot) with the
    keyboard teleop: the dataset has the arm's schema, steering in its units, success labels."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "so101"
    inner = json.dumps({"type": "flowcontrol_so101_sim", "image_size": 32, "max_relative_target": 10.0})
    r = subprocess.run(
        [
            str(BIN / "lerobot-record"),
            "--robot.type=flowcontrol_tap",
            f"--robot.inner={inner}",
            "--teleop.type=flowcontrol_keyboard",
            f"--teleop.policy_path={checkpoint_path('so101_two_block')}",
            "--teleop.key_source=scripted:left_arrow@0.2-0.9,y@1.0-1.4",
            "--dataset.repo_id=local/so101",
            f"--dataset.root={root}",
            "--dataset.num_episodes=1",
            # The schedule's clock is polls / fps: y's poll 30-42 needs 1.4 s at full rate, and
            # the margin keeps it inside the episode on a loaded machine.
            "--dataset.episode_time_s=4",
            "--dataset.reset_time_s=0.3",
            "--dataset.single_task=put the block in the hole",
            "--dataset.push_to_hub=false",
            "--dataset.fps=30",
            "--play_sounds=false",
        ],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    ds = LeRobotDataset("local/so101", root=root, video_backend="pyav")
    names = [
        "shoulder_pan.pos",
        "shoulder_lift.pos",
        "elbow_flex.pos",
        "wrist_flex.pos",
        "wrist_roll.pos",
        "gripper.pos",
    ]
    assert ds.features["observation.state"]["names"] == names and ds.features["action"]["names"] == names
    assert (
        ds.meta.fps == 30
        and "observation.images.front" in ds.features
        and "observation.images.wrist" in ds.features
    )
    active = np.array([bool(ds[i]["steer.active"]) for i in range(ds.num_frames)])
    assert 0 < active.sum() < ds.num_frames
    first = next(i for i in range(ds.num_frames) if active[i])
    np.testing.assert_allclose(
        ds[first]["steer.cartesian"].numpy(), [0, 0.05, 0], atol=1e-6
    )  # the arm's key speed
    # The user action is in the robot's units: degrees near the joint state, gripper 0-100.
    user, state = ds[first]["steer.user_action"].numpy(), ds[first]["observation.state"].numpy()
    assert np.abs(user[:5] - state[:5]).max() < 5.0 and 0 <= user[5] <= 100
    rec = json.loads((root / "meta" / "flowcontrol_episodes.jsonl").read_text().splitlines()[0])
    assert rec["label_source"] == "keys" and rec["success"]


def test_lerobot_eval_runs_the_shipped_so101_policy_on_the_env(cli_env, tmp_path):
    r = subprocess.run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={checkpoint_path('so101_two_block')}",
            "--env.type=flowcontrol_so101",
            "--env.task=two_block",
            "--env.obs_images=false",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            "--policy.device=cpu",
            "--seed=500000",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())["overall"]
    assert info["n_episodes"] == 2 and info["pc_success"] > 0  # a trained policy, not a random one


def test_make_demos_for_the_so101_writes_the_arms_schema(cli_env, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = tmp_path / "demos"
    cmd = [str(BIN / "lerobot-flowcontrol"), "make-demos", "--robot", "so101", "--task", "two_block"]
    r = subprocess.run(
        [*cmd, "--episodes", "2", "--out", str(out), "--images", "none", "--push-prob", "1.0"],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    ds = LeRobotDataset("local/flowcontrol_two_block", root=out)
    assert ds.meta.fps == 30 and ds.meta.robot_type == "so101_sim" and ds.num_episodes == 2
    assert ds.features["action"]["names"][0] == "shoulder_pan.pos"
    # Absolute joint targets in degrees, next to the measured joints; the gripper in 0-100.
    f = ds[ds.num_frames // 2]
    assert (f["action"][:5] - f["observation.state"][:5]).abs().max() < 10 and 0 <= f["action"][5] <= 100
    r = subprocess.run(
        [*cmd, "--episodes", "1", "--out", str(tmp_path / "x"), "--gap-cm", "0"],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode != 0 and "--gap-cm is five_block's" in r.stderr
