"""lerobot-eval evaluates flow control: the key source reads the joint state from the observation the
policy receives, a simulated operator watches the env, and --env.target makes pc_success measure
whether the intent was followed. lerobot-eval seeds torch and the envs from --seed: repeatable."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_flowcontrol.checkpoints import checkpoint_path

BIN = Path(sys.executable).parent


def _eval(cli_env, tmp_path, name, *args, episodes=2, batch=1):
    cmd = [
        str(BIN / "lerobot-eval"),
        f"--policy.path={checkpoint_path('two_block')}",
        "--env.type=flowcontrol_panda",
        "--env.task=two_block",
        "--env.obs_images=false",
        f"--eval.n_episodes={episodes}",
        f"--eval.batch_size={batch}",
        "--policy.device=cpu",
        "--seed=1000",
        f"--output_dir={tmp_path / name}",
        *args,
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, env=cli_env(), cwd=tmp_path, timeout=600)
    info = tmp_path / name / "eval_info.json"
    return r, (
        json.loads(info.read_text())["per_task"][0]["metrics"]["successes"] if info.is_file() else None
    )


@pytest.mark.parametrize("target", ["left", "right"])
def test_keys_held_left_succeed_only_when_left_is_the_target(cli_env, tmp_path, target):
    r, successes = _eval(
        cli_env, tmp_path, target, f"--env.target={target}", "--policy.key_source=scripted:left_arrow@0-1"
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert successes == ([True, True] if target == "left" else [False, False]), successes


def test_a_simulated_operator_runs_under_lerobot_eval(cli_env, tmp_path):
    r, successes = _eval(
        cli_env, tmp_path, "op", "--env.target=left", "--policy.key_source=operator:expert", episodes=1
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert successes is not None and len(successes) == 1


def test_a_steered_batch_is_refused_with_the_fix(cli_env, tmp_path):
    r, _ = _eval(cli_env, tmp_path, "b2", "--policy.key_source=scripted:left_arrow@0-1", batch=2)
    assert r.returncode != 0
    assert "--eval.batch_size=1" in r.stderr, r.stderr[-3000:]
