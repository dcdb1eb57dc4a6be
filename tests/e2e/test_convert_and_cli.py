"""Checkpoint conversion, the console script, and plugin discovery by LeRobot's own CLIs."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


def test_console_script_help_and_convert(cli_env, pi05_ckpt, tmp_path):
    r = subprocess.run(
        [str(BIN / "lerobot-flowcontrol"), "--help"], capture_output=True, text=True, env=cli_env()
    )
    assert r.returncode == 0 and all(
        c in r.stdout for c in ("convert", "make-demos", "checkpoint", "bench", "demo")
    )
    r = subprocess.run(
        [str(BIN / "lerobot-flowcontrol"), "checkpoint", "no_such_task"],
        capture_output=True,
        text=True,
        env=cli_env(),
    )
    assert r.returncode == 1 and "no shipped checkpoint" in r.stderr
    r = subprocess.run(
        [str(BIN / "lerobot-flowcontrol"), "convert", str(pi05_ckpt), str(tmp_path / "fc"), "--tau", "6"],
        capture_output=True,
        text=True,
        env=cli_env(),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "load check passed" in r.stdout
    assert json.loads((tmp_path / "fc" / "config.json").read_text())["steering"]["tau"] == 6
    r = subprocess.run(
        [str(BIN / "lerobot-flowcontrol"), "convert", str(tmp_path / "missing"), str(tmp_path / "x")],
        capture_output=True,
        text=True,
        env=cli_env(),
    )
    assert r.returncode == 1 and "error:" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("cli", ["lerobot-train", "lerobot-eval"])
@pytest.mark.parametrize("policy_type", ["pi05_fc", "pi0_fc", "smolvla_fc"])
def test_lerobot_clis_discover_the_policy_types(cli_env, cli, policy_type):
    r = subprocess.run(
        [str(BIN / cli), f"--policy.type={policy_type}", "--help"],
        capture_output=True,
        text=True,
        env=cli_env(),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "--policy.steering.tau" in r.stdout and "--policy.steering.mode" in r.stdout


@pytest.mark.parametrize("policy_type", ["pi05_fc", "pi0_fc"])
def test_lerobot_train_trains_and_finetunes_a_tiny_fc_policy(cli_env, policy_type, tmp_path, tokenizer_dir):
    from lerobot_flowcontrol.policies.tiny import make_tiny_dataset

    make_tiny_dataset(tmp_path / "data", episodes=2, frames=10)
    common = [
        "--dataset.repo_id=local/tiny_fc",
        f"--dataset.root={tmp_path / 'data'}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--steps=2",
        "--batch_size=2",
        "--num_workers=0",
        "--trackio.enable=false",
        "--save_freq=2",
        "--log_freq=1",
    ]
    scratch = [
        f"--policy.type={policy_type}",
        f"--policy.tokenizer_name={tokenizer_dir}",
        "--policy.chunk_size=16",
        "--policy.n_action_steps=8",
        "--policy.image_resolution=[32,32]",
        "--policy.tokenizer_max_length=48",
        "--policy.steering.tau=4",
    ]
    r = subprocess.run(
        [str(BIN / "lerobot-train"), *common, *scratch, f"--output_dir={tmp_path / 'out'}"],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    ckpt = tmp_path / "out" / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["type"] == policy_type and cfg["steering"]["tau"] == 4
    # Fine-tune from that checkpoint with --policy.path, as users do with pi0.5 checkpoints.
    r = subprocess.run(
        [str(BIN / "lerobot-train"), *common, f"--policy.path={ckpt}", f"--output_dir={tmp_path / 'ft'}"],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert (tmp_path / "ft" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()
    shutil.rmtree(tmp_path / "data")


@pytest.mark.slow
def test_bench_prints_every_figure():
    """Benchmarks are figures, not pass/fail: this only checks that each one is measured and printed."""
    r = subprocess.run(
        [
            str(BIN / "lerobot-flowcontrol"),
            "bench",
            "--repeats",
            "3",
            "--presses",
            "3",
            "--eval-episodes",
            "1",
            "--escalation-episodes",
            "1",
            "--browser-presses",
            "3",
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "MUJOCO_GL": "egl"},
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    for label in (
        "tiny pi05",
        "mode=inversion",
        "IK solve",
        "Env step (env_no_cameras)",
        "Env step (env_2_cameras",
        "Key press -> first steered action",
        "episodes/min",
        "Escalation (shipped two_block",
        "level 1.00 (K=",
        "Browser key-down -> first steered action sent",  # CI installs Chromium: it must not be skipped
    ):
        assert label in r.stdout, (label, r.stdout[-2000:])
