"""Checkpoint conversion, the console script, and plugin discovery by LeRobot's own CLIs."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from lerobot_flowcontrol.checkpoints.convert import (
    UnsupportedPolicyError,
    check_loads,
    convert_checkpoint,
    fc_type_for,
)
from lerobot_flowcontrol.core import EmbodimentMismatchError, SteeringConfig

BIN = Path(sys.executable).parent


def test_convert_copies_weights_and_processors_unchanged(tiny, pi05_ckpt, tmp_path):
    dst = convert_checkpoint(pi05_ckpt, tmp_path / "fc", steering=SteeringConfig(tau=4, dims=[0, 2]))
    # Files and processor artifacts (LeRobot 0.7 saves the tokenizer as a directory beside them).
    copied = [f for f in pi05_ckpt.rglob("*") if f.is_file() and f.name != "config.json"]
    assert any(f.parent != pi05_ckpt for f in copied)  # the tokenizer artifact is among them
    for f in copied:
        rel = f.relative_to(pi05_ckpt)
        assert (dst / rel).read_bytes() == f.read_bytes(), rel
    src_cfg = json.loads((pi05_ckpt / "config.json").read_text())
    dst_cfg = json.loads((dst / "config.json").read_text())
    assert (
        dst_cfg["type"] == "pi05_fc"
        and dst_cfg["steering"]["tau"] == 4
        and dst_cfg["steering"]["dims"] == [0, 2]
    )
    assert {k: v for k, v in dst_cfg.items() if k in src_cfg and k != "type"} == {
        k: v for k, v in src_cfg.items() if k != "type"
    }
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


def test_convert_names_the_embodiment(tiny, pi05_ckpt, tmp_path):
    dst = convert_checkpoint(pi05_ckpt, tmp_path / "so101_fc", embodiment="so101", check=False)
    assert json.loads((dst / "config.json").read_text())["embodiment"] == "so101"
    with pytest.raises(EmbodimentMismatchError, match="unknown embodiment 'ur5'"):
        convert_checkpoint(pi05_ckpt, tmp_path / "ur5_fc", embodiment="ur5", check=False)
    assert not (tmp_path / "ur5_fc").exists()
