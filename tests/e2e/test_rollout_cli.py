"""lerobot-rollout on the simulated robots: the shipped state-only policies run, with and without keys.

lerobot-rollout seeds nothing, so the policies' noise differs per run: the key presses start with
the episode, where the harness measured them to take the arm left on every seed (60/60 on the
SO-101 at tau 16, 30/30 on the Panda at tau 8)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_flowcontrol.checkpoints import checkpoint_path

BIN = Path(sys.executable).parent


def _rollout(cli_env, tmp_path, policy, robot_args, fps, keys=None, seconds=6):
    cmd = [
        str(BIN / "lerobot-rollout"),
        f"--policy.path={checkpoint_path(policy)}",
        *robot_args,
        f"--fps={fps}",
        f"--duration={seconds}",
        "--strategy.type=base",
        "--inference.type=sync",
    ]
    if keys:
        cmd.append(f"--policy.key_source={keys}")
    return subprocess.run(cmd, capture_output=True, text=True, env=cli_env(), cwd=tmp_path, timeout=300)


@pytest.mark.parametrize("keys", [None, "scripted:left_arrow@0-2"])
def test_the_shipped_panda_policy_runs_under_lerobot_rollout(cli_env, tmp_path, keys):
    """It used to stop with KeyError 'observation.environment_state': the rollout builds the
    observation from the robot's features only; the preprocessor now takes the object poses the
    simulated robot publishes."""
    robot = ["--robot.type=flowcontrol_panda_sim", "--robot.task=two_block", "--robot.camera_names=[]"]
    r = _rollout(cli_env, tmp_path, "two_block", robot, 15, keys)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    assert "flowcontrol_panda_sim: trial 0 (seed 0)" in out, out[-3000:]
    if keys:  # held left from the start for 2 s: the arm goes down to the left block
        assert "reached block_left" in out, out[-3000:]


def test_the_shipped_so101_policy_runs_under_lerobot_rollout_through_the_tap(cli_env, tmp_path):
    inner = json.dumps({"type": "flowcontrol_so101_sim", "camera_names": []})
    robot = ["--robot.type=flowcontrol_tap", f"--robot.inner={inner}"]
    r = _rollout(cli_env, tmp_path, "so101_two_block", robot, 30, "scripted:left_arrow@0-1.5")
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    assert "flowcontrol_so101_sim: trial 0 (seed 0)" in out and "reached block_left" in out, out[-3000:]
