"""Checkpoint conversion, the console script, and plugin discovery by LeRobot's own CLIs."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from lerobot_flowcontrol.convert import UnsupportedPolicyError, check_loads, convert_checkpoint, fc_type_for
from lerobot_flowcontrol.steering import SteeringConfig

BIN = Path(sys.executable).parent


def _env(**extra):
    env = dict(os.environ, FLOWCONTROL_TINY_PI="1", HF_HUB_OFFLINE="1", PYTHONUNBUFFERED="1")
    env.update(extra)
    return env


def test_convert_copies_weights_and_processors_unchanged(tiny, pi05_ckpt, tmp_path):
    dst = convert_checkpoint(pi05_ckpt, tmp_path / "fc", steering=SteeringConfig(tau=4, dims=[0, 2]))
    for f in pi05_ckpt.iterdir():
        if f.name != "config.json":
            assert (dst / f.name).read_bytes() == f.read_bytes(), f.name
    src_cfg = json.loads((pi05_ckpt / "config.json").read_text())
    dst_cfg = json.loads((dst / "config.json").read_text())
    assert dst_cfg["type"] == "pi05_fc" and dst_cfg["steering"]["tau"] == 4 and dst_cfg["steering"]["dims"] == [0, 2]
    assert {k: v for k, v in dst_cfg.items() if k in src_cfg and k != "type"} == {k: v for k, v in src_cfg.items() if k != "type"}
    assert check_loads(dst)["tensors"] > 50


def test_round_trip_save_pretrained_and_policy_path(tiny, pi05_fc_ckpt, tmp_path):
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

    cfg = PreTrainedConfig.from_pretrained(pi05_fc_ckpt)
    policy = get_policy_class(cfg.type).from_pretrained(pi05_fc_ckpt, config=cfg)
    policy.save_pretrained(tmp_path / "again")
    again_cfg = PreTrainedConfig.from_pretrained(tmp_path / "again")
    again = get_policy_class(again_cfg.type).from_pretrained(tmp_path / "again", config=again_cfg)
    a, b = policy.state_dict(), again.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    file_sd = load_file(str(pi05_fc_ckpt / "model.safetensors"))
    assert all(torch.equal(b[k], v) for k, v in file_sd.items() if k in b)


def test_unsupported_and_bad_sources_fail_clearly(tiny, pi05_ckpt, tmp_path):
    assert fc_type_for("pi05") == "pi05_fc" and fc_type_for("pi0") == "pi0_fc"
    with pytest.raises(UnsupportedPolicyError, match="autoregressively"):
        fc_type_for("pi0_fast")
    with pytest.raises(UnsupportedPolicyError, match="no flow-matching action head"):
        fc_type_for("act")
    fake = tmp_path / "act"
    fake.mkdir()
    (fake / "config.json").write_text(json.dumps({"type": "diffusion"}))
    (fake / "model.safetensors").write_bytes(b"")
    with pytest.raises(UnsupportedPolicyError, match="'diffusion'"):
        convert_checkpoint(fake, tmp_path / "out")
    with pytest.raises(FileNotFoundError, match="could not be fetched"):
        convert_checkpoint(tmp_path / "nope", tmp_path / "out2")
    convert_checkpoint(pi05_ckpt, tmp_path / "out3", check=False)
    with pytest.raises(FileExistsError, match="--overwrite"):
        convert_checkpoint(pi05_ckpt, tmp_path / "out3", check=False)


def test_console_script_help_and_convert(pi05_ckpt, tmp_path):
    r = subprocess.run([str(BIN / "lerobot-flowcontrol"), "--help"], capture_output=True, text=True, env=_env())
    assert r.returncode == 0 and all(c in r.stdout for c in ("convert", "make-demos", "checkpoint", "bench", "demo"))
    r = subprocess.run([str(BIN / "lerobot-flowcontrol"), "checkpoint", "no_such_task"], capture_output=True, text=True, env=_env())
    assert r.returncode == 1 and "no shipped checkpoint" in r.stderr
    r = subprocess.run([str(BIN / "lerobot-flowcontrol"), "convert", str(pi05_ckpt), str(tmp_path / "fc"), "--tau", "6"],
                       capture_output=True, text=True, env=_env())
    assert r.returncode == 0, r.stderr[-2000:]
    assert "load check passed" in r.stdout
    assert json.loads((tmp_path / "fc" / "config.json").read_text())["steering"]["tau"] == 6
    r = subprocess.run([str(BIN / "lerobot-flowcontrol"), "convert", str(tmp_path / "missing"), str(tmp_path / "x")],
                       capture_output=True, text=True, env=_env())
    assert r.returncode == 1 and "error:" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("cli", ["lerobot-train", "lerobot-eval"])
@pytest.mark.parametrize("policy_type", ["pi05_fc", "pi0_fc"])
def test_lerobot_clis_discover_the_policy_types(cli, policy_type):
    r = subprocess.run([str(BIN / cli), f"--policy.type={policy_type}", "--help"], capture_output=True, text=True, env=_env())
    assert r.returncode == 0, r.stderr[-2000:]
    assert "--policy.steering.tau" in r.stdout and "--policy.steering.mode" in r.stdout


@pytest.mark.parametrize("policy_type", ["pi05_fc", "pi0_fc"])
def test_lerobot_train_trains_and_finetunes_a_tiny_fc_policy(policy_type, tmp_path, tokenizer_dir):
    from lerobot_flowcontrol.tiny import make_tiny_dataset

    make_tiny_dataset(tmp_path / "data", episodes=2, frames=10)
    common = [
        "--dataset.repo_id=local/tiny_fc", f"--dataset.root={tmp_path / 'data'}", "--policy.device=cpu",
        "--policy.push_to_hub=false", "--steps=2", "--batch_size=2", "--num_workers=0", "--wandb.enable=false",
        "--save_freq=2", "--log_freq=1",
    ]
    scratch = [f"--policy.type={policy_type}", f"--policy.tokenizer_name={tokenizer_dir}", "--policy.chunk_size=16",
               "--policy.n_action_steps=8", "--policy.image_resolution=[32,32]", "--policy.tokenizer_max_length=48",
               "--policy.steering.tau=4"]
    r = subprocess.run([str(BIN / "lerobot-train"), *common, *scratch, f"--output_dir={tmp_path / 'out'}"],
                       capture_output=True, text=True, env=_env(), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    ckpt = tmp_path / "out" / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["type"] == policy_type and cfg["steering"]["tau"] == 4
    # Fine-tune from that checkpoint with --policy.path, as users do with pi0.5 checkpoints.
    r = subprocess.run([str(BIN / "lerobot-train"), *common, f"--policy.path={ckpt}", f"--output_dir={tmp_path / 'ft'}"],
                       capture_output=True, text=True, env=_env(), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (tmp_path / "ft" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()
    shutil.rmtree(tmp_path / "data")


@pytest.mark.slow
def test_bench_prints_every_figure():
    """Benchmarks are figures, not pass/fail: this only checks that each one is measured and printed."""
    r = subprocess.run([str(BIN / "lerobot-flowcontrol"), "bench", "--repeats", "3", "--presses", "3", "--eval-episodes", "1"],
                       capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"}, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    for label in ("tiny pi05", "mode=inversion", "IK solve", "Env step (env_no_cameras)", "Env step (env_2_cameras",
                  "Key press -> first steered action", "episodes/min"):
        assert label in r.stdout, (label, r.stdout[-2000:])
