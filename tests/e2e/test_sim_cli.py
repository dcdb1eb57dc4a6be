"""The MuJoCo simulation: tasks, success tests, experts, and its LeRobot / gymnasium faces."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


def test_lerobot_eval_runs_a_policy_on_the_env(cli_env, pi05_fc_ckpt, tmp_path):
    out = tmp_path / "eval"
    r = subprocess.run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={pi05_fc_ckpt}",
            "--env.type=flowcontrol_panda",
            "--env.task=two_block",
            "--env.image_size=32",
            "--env.episode_length=10",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            "--policy.device=cpu",
            f"--output_dir={out}",
        ],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2
    assert len(info["per_task"][0]["metrics"]["successes"]) == 2
    assert list((out / "videos").rglob("*.mp4"))
    # The language policy was prompted with the task's instruction, not the task's name (LeRobot 0.7
    # reads it from the sim settings: gymnasium's wrappers hide the env's task_description).
    from lerobot_flowcontrol.sim.tasks import TwoBlock

    prompts = json.loads((out / "task_descriptions.json").read_text())
    assert set(prompts.values()) == {TwoBlock.instruction}, prompts
    # --eval.recording=true: LeRobot writes the rollouts as datasets (one batch = all episodes).
    rec = tmp_path / "eval_rec"
    r = subprocess.run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={pi05_fc_ckpt}",
            "--env.type=flowcontrol_panda",
            "--env.task=two_block",
            "--env.image_size=32",
            "--env.episode_length=6",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            "--eval.recording=true",
            "--policy.device=cpu",
            f"--output_dir={rec}",
        ],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    roots = sorted(p.parent.parent for p in (rec / "recordings").rglob("meta/info.json"))
    assert len(roots) == 2  # one dataset per vectorised env
    ds = LeRobotDataset("eval_recording", root=roots[0], video_backend="pyav")
    assert ds.num_frames == 6 and "observation.images.scene" in ds.features and "next.success" in ds.features


def test_make_demos_writes_resumes_and_refuses(cli_env, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = tmp_path / "demos"
    cmd = [
        str(BIN / "lerobot-flowcontrol"),
        "make-demos",
        "--task",
        "two_block",
        "--out",
        str(out),
        "--images",
        "none",
    ]
    r = subprocess.run(cmd + ["--episodes", "2"], capture_output=True, text=True, env=cli_env())
    assert r.returncode == 0, r.stderr[-3000:]
    r = subprocess.run(cmd + ["--episodes", "2"], capture_output=True, text=True, env=cli_env())
    assert r.returncode == 1 and "--resume" in r.stderr
    r = subprocess.run(cmd + ["--episodes", "3", "--resume"], capture_output=True, text=True, env=cli_env())
    assert r.returncode == 0, r.stderr[-3000:]
    ds = LeRobotDataset("local/flowcontrol_two_block", root=out)
    assert ds.num_episodes == 3
    recs = [
        json.loads(line) for line in (out / "meta" / "flowcontrol_episodes.jsonl").read_text().splitlines()
    ]
    assert [r["seed"] for r in recs] == [0, 1, 2] and all(r["success"] for r in recs)
    frame = ds[0]
    assert frame["action"].shape == (8,) and frame["observation.environment_state"].shape == (16,)
    last = ds[ds.num_frames - 1]
    assert bool(last["next.success"])


@pytest.mark.slow
def test_lerobot_train_reads_a_video_demo_dataset(cli_env, tmp_path, tokenizer_dir):
    out = tmp_path / "demos"
    r = subprocess.run(
        [
            str(BIN / "lerobot-flowcontrol"),
            "make-demos",
            "--task",
            "two_block",
            "--episodes",
            "2",
            "--out",
            str(out),
            "--image-size",
            "32",
        ],
        capture_output=True,
        text=True,
        env=cli_env(),
    )
    assert r.returncode == 0, r.stderr[-3000:]
    r = subprocess.run(
        [
            str(BIN / "lerobot-train"),
            "--dataset.repo_id=local/flowcontrol_two_block",
            f"--dataset.root={out}",
            "--dataset.video_backend=pyav",
            "--policy.type=pi05_fc",
            f"--policy.tokenizer_name={tokenizer_dir}",
            "--policy.chunk_size=16",
            "--policy.n_action_steps=8",
            "--policy.image_resolution=[32,32]",
            "--policy.tokenizer_max_length=48",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--steps=2",
            "--batch_size=2",
            "--num_workers=0",
            "--trackio.enable=false",
            f"--output_dir={tmp_path / 'train'}",
        ],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert (tmp_path / "train" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()
