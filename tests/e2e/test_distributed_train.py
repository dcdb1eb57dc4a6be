"""Training with several processes through Hugging Face accelerate (LeRobot's own multi-GPU path),
here as two CPU processes: ``torchrun --nproc_per_node 2`` gives accelerate's MULTI_CPU with gloo
(``accelerate launch --cpu --num_processes 2`` starts a single process)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

BIN = Path(sys.executable).parent
HERE = Path(__file__).parent
# A few steps of a tiny policy: well under a minute when it ends; longer is a hang.
TRAIN_TIMEOUT_S = 300


def _torchrun(*args: str) -> list[str]:
    return [str(BIN / "torchrun"), "--standalone", "--nproc_per_node", "2", *args]


@pytest.fixture(scope="module")
def camera_demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("ddp") / "demos"
    r = subprocess.run(
        [str(BIN / "lerobot-flowcontrol"), "make-demos", "--task", "two_block", "--episodes", "3"]
        + ["--out", str(out), "--images", "image", "--image-size", "32", "--seed", "7"],
        capture_output=True,
        text=True,
        env=dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl"),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return out


def test_each_process_draws_its_own_shard_from_the_in_memory_reader(camera_demos, tmp_path, cli_env):
    r = subprocess.run(
        _torchrun(str(HERE / "ddp_shards.py"), str(camera_demos), str(tmp_path), "4", "3"),
        capture_output=True,
        text=True,
        env=cli_env(OMP_NUM_THREADS="1"),
    )
    assert r.returncode == 0, r.stderr[-3000:]
    ranks = [json.loads((tmp_path / f"rank{i}.json").read_text()) for i in range(2)]
    assert all(rank["world"] == 2 for rank in ranks)
    first, second = (rank["batches"] for rank in ranks)
    assert len(first) == len(second) == 3 and all(len(b) == 4 for b in first + second)
    # Rank r gets the single-process batches r, r + 2, ...: one permutation, each its own share.
    assert ranks[0]["reference"] == ranks[1]["reference"]
    interleaved = [b for pair in zip(first, second, strict=True) for b in pair]
    assert interleaved == ranks[0]["reference"]
    assert not {i for b in first for i in b} & {i for b in second for i in b}
    for rank in ranks:  # camera frames from the in-memory reader, as LeRobot serves them
        assert set(rank["images"]) == {"observation.images.scene", "observation.images.wrist"}
        for shape, lo, hi in rank["images"].values():
            assert shape == [4, 3, 32, 32] and 0.0 <= lo < hi <= 1.0


def _train(
    tmp_path: Path, demos: Path, policy_args: list[str], cli_env
) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp_path / "train"
    proc = subprocess.Popen(
        _torchrun("--no-python", str(BIN / "lerobot-flowcontrol"), "train")
        + [
            "--dataset.repo_id=local/flowcontrol_two_block",
            f"--dataset.root={demos}",
            *policy_args,
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--steps=4",
            "--save_freq=4",
            "--batch_size=4",
            "--num_workers=0",
            "--log_freq=2",
            "--trackio.enable=false",
            f"--output_dir={out}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=cli_env(OMP_NUM_THREADS="1", FLOWCONTROL_TINY_PI="0"),
        cwd=tmp_path,
        start_new_session=True,  # its own process group: a hung worker is stopped with torchrun
    )
    last = out / "checkpoints" / "last"
    try:
        stdout, stderr = proc.communicate(timeout=TRAIN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        # torch's gloo process group can deadlock in its destructor once training is over (a
        # worker thread waits for the GIL that the freeing thread holds: pytorch/pytorch#56297).
        # That one hang is let through when the last checkpoint is complete; any other is a failure.
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        step = last / "training_state" / "training_step.json"
        done = step.is_file() and json.loads(step.read_text())["step"] == 4
        assert done, f"torchrun hung before the last checkpoint was written:\n{stderr[-3000:]}"
        print(f"torchrun hung after the last checkpoint ({TRAIN_TIMEOUT_S} s); stopped", file=sys.stderr)
    else:
        assert proc.returncode == 0, stderr[-3000:]
    r = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    # LeRobot 0.7 counts the processes as data-parallel workers (and gradient accumulation steps).
    assert "Effective batch size: 4 x 2 dp workers x 1 grad accum = 8" in r.stderr, r.stderr[-3000:]
    assert "preloaded" in r.stderr  # the package's reader (LeRobot logs the main process only)
    assert "smpl:32" in r.stderr  # 4 steps of the effective batch
    return r, last / "pretrained_model"


@pytest.mark.slow
def test_two_process_training_of_the_small_policy(camera_demos, tmp_path, cli_env):
    _, ckpt = _train(
        tmp_path,
        camera_demos,
        ["--policy.type=smallflow_fc", "--policy.width=32", "--policy.depth=1"],
        cli_env,
    )
    from lerobot_flowcontrol.policies.smallflow_fc.modeling_smallflow_fc import SmallFlowFCPolicy

    policy = SmallFlowFCPolicy.from_pretrained(ckpt)
    assert all(torch.isfinite(p).all() for p in policy.parameters())


@pytest.mark.slow
def test_two_process_training_of_a_small_pi05(camera_demos, tmp_path, cli_env):
    from lerobot_flowcontrol.policies.tokenizers import packaged_tokenizer

    vocab = len(packaged_tokenizer("flowcontrol:words"))
    args = [
        "--policy.type=pi05_fc",
        "--policy.tokenizer_name=flowcontrol:words",
        f"--policy.backbone.vocab_size={vocab}",
        "--policy.backbone.width=32",
        "--policy.backbone.depth=1",
        "--policy.backbone.mlp_dim=64",
        "--policy.backbone.head_dim=8",
        "--policy.backbone.vision_width=16",
        "--policy.backbone.number_embedding=fourier",
        "--policy.image_resolution=[32,32]",
        "--policy.chunk_size=8",
        "--policy.n_action_steps=4",
        "--policy.gradient_checkpointing=false",
    ]
    _, ckpt = _train(tmp_path, camera_demos, args, cli_env)
    weights = load_file(str(ckpt / "model.safetensors"))
    assert weights[
        "model.paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight"
    ].shape == (vocab, 32)
    assert all(torch.isfinite(v).all() for v in weights.values())
    from lerobot_flowcontrol.policies.backbone import fourier_number_rows

    rows = weights["model.paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight"][4:260]
    ratio = rows / fourier_number_rows(32)  # the fixed rows came through DDP's all-reduce unchanged
    assert float(ratio.std()) < 1e-5 * float(ratio.abs().mean())
