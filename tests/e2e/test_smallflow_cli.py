"""The small flow-matching policy ``smallflow_fc``: trains, acts, and steers through the shared path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


def _lerobot_eval_two_block(policy: Path | str, out: Path, env: dict, *flags: str) -> dict:
    """``lerobot-eval`` of a state-only policy on two_block, 2 episodes in 2 envs; its eval_info.json."""
    r = subprocess.run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={policy}",
            "--env.type=flowcontrol_panda",
            "--env.task=two_block",
            "--env.obs_images=false",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            "--policy.device=cpu",
            *flags,
            f"--output_dir={out}",
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=out.parent,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads((out / "eval_info.json").read_text())


@pytest.mark.slow
def test_lerobot_train_and_eval_on_sim_demos(tmp_path):
    env = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl")
    demos = tmp_path / "demos"
    r = subprocess.run(
        [
            str(BIN / "lerobot-flowcontrol"),
            "make-demos",
            "--task",
            "two_block",
            "--episodes",
            "3",
            "--out",
            str(demos),
            "--images",
            "none",
        ],
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    r = subprocess.run(
        [
            str(BIN / "lerobot-train"),
            "--dataset.repo_id=local/flowcontrol_two_block",
            f"--dataset.root={demos}",
            "--policy.type=smallflow_fc",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--policy.width=32",
            "--policy.depth=1",
            "--steps=4",
            "--save_freq=2",
            "--batch_size=8",
            "--num_workers=0",
            "--trackio.enable=false",
            f"--output_dir={tmp_path / 'train'}",
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    # The recipe's last step: the run's checkpoints averaged into the one that is evaluated.
    ckpt = tmp_path / "avg"
    r = subprocess.run(
        [
            str(BIN / "lerobot-flowcontrol"),
            "average-checkpoints",
            "--run",
            str(tmp_path / "train"),
            "--out",
            str(ckpt),
        ],
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 0 and "averaged 2 checkpoints" in r.stdout, r.stdout + r.stderr[-2000:]
    info = _lerobot_eval_two_block(ckpt, tmp_path / "eval", env, "--env.episode_length=20")
    assert info["overall"]["n_episodes"] == 2


# Actions executed per chunk, as the model card's table gives them: the relabelled fine-tunes run 4.
SHIPPED_N_ACTION_STEPS = {"two_block": 8, "marker_bowl": 4, "five_block": 4, "so101_two_block": 8}


@pytest.mark.parametrize("name", sorted(SHIPPED_N_ACTION_STEPS))
def test_shipped_checkpoint_path_and_size(name):
    r = subprocess.run([str(BIN / "lerobot-flowcontrol"), "checkpoint", name], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    path = Path(r.stdout.strip())
    cfg = json.loads((path / "config.json").read_text())
    assert cfg["type"] == "smallflow_fc" and cfg["chunk_size"] == 16
    assert cfg["n_action_steps"] == SHIPPED_N_ACTION_STEPS[name]
    assert sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) < 20e6


@pytest.mark.slow
def test_shipped_checkpoint_acts_through_lerobot_eval(tmp_path):
    """Vectorised: 2 envs in LeRobot's AsyncVectorEnv (one process each) and in its SyncVectorEnv
    give the same episodes, since the policy's noise is drawn in the main process either way."""
    from lerobot_flowcontrol.checkpoints import checkpoint_path

    env = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl")
    metrics = {}
    for use_async in ("true", "false"):
        info = _lerobot_eval_two_block(
            checkpoint_path("two_block"),
            tmp_path / f"eval_{use_async}",
            env,
            f"--eval.use_async_envs={use_async}",
            "--seed=500000",
        )
        assert info["overall"]["n_episodes"] == 2 and info["overall"]["pc_success"] > 0  # trained, not random
        metrics[use_async] = {
            k: v for k, v in info["per_task"][0]["metrics"].items() if not k.endswith("video_paths")
        }
    assert set(metrics["true"]) >= {"sum_rewards", "max_rewards", "successes"}
    assert metrics["true"] == metrics["false"]


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["panda", "so101"])
def test_demo_job_writes_table_plot_and_strip(tmp_path, robot):
    env = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl")
    r = subprocess.run(
        [
            str(BIN / "lerobot-flowcontrol"),
            "demo",
            "--robot",
            robot,
            "--episodes",
            "2",
            "--out",
            str(tmp_path / "demo"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "| autonomous | 2 |" in r.stdout and "keyboard left tau=16" in r.stdout
    prefix = "" if robot == "panda" else f"{robot}_"
    for f in ("two_block_sweep.json", "two_block_sweep.png", "two_block_strip.png"):
        assert (tmp_path / "demo" / f"{prefix}{f}").stat().st_size > 1000, f
