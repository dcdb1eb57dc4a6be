"""lerobot-rollout on the simulated robots: the shipped state-only policies run, with and without keys.

lerobot-rollout seeds nothing, so the policies' noise differs per run: the key presses start with
the episode and last long enough that the harness measured them to take the arm to the left block
first on every seed (60/60 for each arm on the shipped checkpoints). The SO-101's press is 2.5 s:
held 1.5 s, its re-shipped checkpoint (partial noising) reached the right block first on 3 of 20."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_flowcontrol.checkpoints import checkpoint_path
from lerobot_flowcontrol.sim.tasks import TwoBlock

BIN = Path(sys.executable).parent


PANDA_ROBOT = ["--robot.type=flowcontrol_panda_sim", "--robot.task=two_block", "--robot.camera_names=[]"]
BASE_SYNC = ("--strategy.type=base", "--inference.type=sync")


def _rollout(
    cli_env,
    tmp_path,
    policy,
    robot_args,
    fps,
    keys=None,
    seconds=6,
    run=BASE_SYNC,
    until=None,
    run_until=None,
):
    """``run``: the strategy and inference flags (and whatever else they need). With ``until``, the
    rollout runs until a line containing it is printed (``run_until``), not for ``seconds``."""
    cmd = [
        str(BIN / "lerobot-rollout"),
        f"--policy.path={checkpoint_path(policy)}",
        *robot_args,
        f"--fps={fps}",
        *([f"--duration={seconds if until is None else 600}"] if seconds else []),
        *run,
    ]
    if keys:
        cmd.append(f"--policy.key_source={keys}")
    if until is None:
        return subprocess.run(cmd, capture_output=True, text=True, env=cli_env(), cwd=tmp_path, timeout=300)
    return run_until(cmd, until, cli_env(), tmp_path)


@pytest.mark.parametrize("keys", [None, "scripted:left_arrow@0-2"])
def test_the_shipped_panda_policy_runs_under_lerobot_rollout(cli_env, tmp_path, keys, run_until):
    """It used to stop with KeyError 'observation.environment_state': the rollout builds the
    observation from the robot's features only; the preprocessor now takes the object poses the
    simulated robot publishes."""
    robot = PANDA_ROBOT
    until = (
        ("flowcontrol_panda_sim: trial 0 reached", "flowcontrol_panda_sim: trial 0 (seed 0)")
        if keys
        else None
    )
    r = _rollout(cli_env, tmp_path, "two_block", robot, 15, keys, until=until, run_until=run_until)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    assert "flowcontrol_panda_sim: trial 0 (seed 0)" in out, out[-3000:]
    if keys:  # held left from the start for 2 s: the arm goes down to the left block
        assert "trial 0 reached block_left" in out, out[-3000:]


def test_the_shipped_so101_policy_runs_under_lerobot_rollout_through_the_tap(cli_env, tmp_path, run_until):
    inner = json.dumps({"type": "flowcontrol_so101_sim", "camera_names": []})
    robot = ["--robot.type=flowcontrol_tap", f"--robot.inner={inner}"]
    r = _rollout(
        cli_env,
        tmp_path,
        "so101_two_block",
        robot,
        30,
        "scripted:left_arrow@0-4",
        until=("flowcontrol_so101_sim: trial 0 reached", "flowcontrol_so101_sim: trial 0 (seed 0)"),
        run_until=run_until,
    )
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    assert "flowcontrol_so101_sim: trial 0 reached block_left" in out, out[-3000:]
    assert "flowcontrol_so101_sim: trial 0 (seed 0)" in out, out[-3000:]


def test_an_episodic_rollout_recording_carries_the_steering_and_labels(cli_env, tmp_path):
    """lerobot-rollout --strategy.type=episodic records through the simulated robot, which logs each
    tick with the key source's reading: the dataset gets the steer.* features and success labels,
    and select-successful works on it as on a lerobot-record dataset.

    The episodes last the task's own time, the time the harness measures success in: the steered
    policy places late in a 10 s episode, which ran out on both episodes of one CI run."""
    root = tmp_path / "rollout_steered"
    episodic = (
        "--strategy.type=episodic",
        "--inference.type=sync",
        "--dataset.repo_id=local/rollout_steered",
        f"--dataset.root={root}",
        "--dataset.num_episodes=2",
        "--dataset.fps=15",  # LeRobot 0.7 checks it against --fps; its default is 30
        f"--dataset.episode_time_s={TwoBlock.max_seconds:g}",
        "--dataset.reset_time_s=1",
        f"--dataset.single_task={TwoBlock.instruction}",
        "--dataset.push_to_hub=false",
    )
    r = _rollout(
        cli_env, tmp_path, "two_block", PANDA_ROBOT, 15, "scripted:left_arrow@0-1", seconds=None, run=episodic
    )
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    assert "steering features and success labels attached" in out, out[-3000:]
    info = json.loads((root / "meta" / "info.json").read_text())
    for key in (
        "steer.active",
        "steer.keys",
        "steer.user_action",
        "next.success",
        "observation.environment_state",
    ):
        assert key in info["features"], key
    episodes = [
        json.loads(line) for line in (root / "meta" / "flowcontrol_episodes.jsonl").read_text().splitlines()
    ]
    assert [e["trials"] for e in episodes] == [[0], [1]]  # a fresh trial per episode
    # The keys restart with each episode: the first second of both is steered.
    assert all(14 <= e["steered_frames"] <= 16 for e in episodes), episodes
    assert all(e["label_source"] == "sim" for e in episodes)
    ok = [e["episode_index"] for e in episodes if e["success"]]
    assert ok, episodes  # held left from the start: the harness places it on nearly every seed
    dst = tmp_path / "selected"
    r = subprocess.run(
        [
            str(BIN / "lerobot-flowcontrol"),
            "select-successful",
            str(root),
            str(dst),
            f"--base-policy={checkpoint_path('two_block')}",
        ],
        capture_output=True,
        text=True,
        env=cli_env(),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads((dst / "meta" / "info.json").read_text())["total_episodes"] == len(ok)


@pytest.mark.parametrize("policy", ["marker_bowl", "five_block"])
def test_the_other_shipped_panda_policies_run_steered_under_lerobot_rollout(cli_env, tmp_path, policy):
    robot = ["--robot.type=flowcontrol_panda_sim", f"--robot.task={policy}", "--robot.camera_names=[]"]
    r = _rollout(cli_env, tmp_path, policy, robot, 15, "scripted:left_arrow@0-1", seconds=3)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    assert "flowcontrol_panda_sim: trial 0 (seed 0)" in out, out[-3000:]


def test_lerobot_rollout_with_rtc_runs_a_steered_policy(cli_env, tmp_path):
    """--inference.type=rtc samples chunks in a thread, several per control tick or one every few;
    the key source's clock follows the robot's observations, so the scripted press lasts its 2 s."""
    rtc = (
        "--strategy.type=base",
        "--inference.type=rtc",
        "--inference.rtc.execution_horizon=8",
        "--inference.queue_threshold=8",
    )
    r = _rollout(cli_env, tmp_path, "two_block", PANDA_ROBOT, 15, "scripted:left_arrow@0-2", run=rtc)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    assert "RTC inference thread started" in out and "flowcontrol_panda_sim: trial 0" in out, out[-3000:]
