"""Turn a pi0 / pi0.5 / SmolVLA checkpoint into a ``*_fc`` one, and check that every weight loads.

Only ``config.json`` changes (``type`` and the flow-control fields); weights and processor files
are copied byte for byte, so the converted policy is the same network with steering available.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path

import lerobot_flowcontrol.policies  # noqa: F401  (registers the *_fc types that the load check needs)
from lerobot_flowcontrol.core.config import SteeringConfig
from lerobot_flowcontrol.core.errors import (
    FlowControlError,
    InputNotFoundError,
    InvalidInputError,
    OutputExistsError,
    WeightsNotLoadedError,
)
from lerobot_flowcontrol.embodiment import get_embodiment

#: parent type -> steerable type
FC_TYPES = {"pi05": "pi05_fc", "pi0": "pi0_fc", "smolvla": "smolvla_fc"}
AUTOREGRESSIVE = {"pi0_fast", "pi0fast"}


class UnsupportedPolicyError(FlowControlError, ValueError):
    pass


def fc_type_for(policy_type: str) -> str:
    """The ``*_fc`` type that steers ``policy_type``, or a clear error saying what is needed."""
    if policy_type in FC_TYPES.values():
        return policy_type
    if policy_type in FC_TYPES:
        return FC_TYPES[policy_type]
    if policy_type in AUTOREGRESSIVE:
        raise UnsupportedPolicyError(
            f"'{policy_type}' decodes actions autoregressively as FAST tokens: it has no flow ODE "
            "whose initial condition could be steered. Use a pi0, pi0.5 or SmolVLA checkpoint (flow-matching "
            "action expert) instead."
        )
    raise UnsupportedPolicyError(
        f"'{policy_type}' has no flow-matching action head. Flow control needs a policy that samples "
        "actions with LeRobot's Euler flow loop from Gaussian noise: pi0, pi0.5 and SmolVLA are supported "
        f"(types {sorted(FC_TYPES)}); a custom flow policy can use FlowSteeringMixin."
    )


def resolve_checkpoint(src: str) -> Path:
    """A local directory, or a hub repo id downloaded into the HF cache (needs the network)."""
    p = Path(src)
    if p.is_dir():
        if not (p / "config.json").is_file():
            raise InputNotFoundError(f"{p} has no config.json: is it a LeRobot policy checkpoint directory?")
        return p
    if p.exists():
        raise NotADirectoryError(f"{src} is a file; pass the checkpoint directory (with config.json)")
    try:
        from huggingface_hub import snapshot_download

        return Path(snapshot_download(src))
    except Exception as e:  # noqa: BLE001 - turned into an actionable message
        raise InputNotFoundError(
            f"'{src}' is not a local directory and could not be fetched from the Hugging Face hub "
            f"({type(e).__name__}: {e}). On a machine with internet run "
            f"`huggingface-cli download {src} --local-dir DIR` and pass DIR."
        ) from e


def convert_checkpoint(
    src: str | Path,
    dst: str | Path,
    *,
    steering: SteeringConfig | None = None,
    tokenizer_name: str | None = None,
    embodiment: str | None = None,
    overwrite: bool = False,
    check: bool = True,
) -> Path:
    """Write a ``*_fc`` copy of ``src`` to ``dst`` and (by default) verify it loads completely.

    ``embodiment`` names the robot the policy was trained on (``lerobot_flowcontrol.embodiment``);
    None leaves the default, the Panda of DROID checkpoints.
    """
    if embodiment is not None:
        get_embodiment(embodiment)
    src_dir = resolve_checkpoint(str(src))
    dst = Path(dst)
    if dst.resolve() == src_dir.resolve():
        raise InvalidInputError("DST must differ from SRC: the source checkpoint is never modified")
    if dst.exists() and any(dst.iterdir()):
        if not overwrite:
            raise OutputExistsError(f"{dst} exists and is not empty; pass --overwrite to replace it")
        shutil.rmtree(dst)
    config = json.loads((src_dir / "config.json").read_text())
    parent_type = config.get("type")
    if parent_type is None:
        raise InvalidInputError(f"{src_dir / 'config.json'} has no 'type' field")
    fc_type = fc_type_for(parent_type)
    if not (src_dir / "model.safetensors").is_file():
        raise InputNotFoundError(f"{src_dir} has no model.safetensors; nothing to convert")

    dst.mkdir(parents=True, exist_ok=True)
    for f in src_dir.iterdir():
        if f.name == "config.json" or f.name.startswith("."):
            continue
        if f.is_dir():
            shutil.copytree(f, dst / f.name)
        else:
            shutil.copy2(f, dst / f.name)
    steering = steering or SteeringConfig(**config.get("steering", {}))
    steering.validate()
    config["type"] = fc_type
    config["steering"] = asdict(steering)
    config.setdefault("replan_on_steering_change", True)
    config.setdefault("check_weights_loaded", True)
    if tokenizer_name:
        config["tokenizer_name"] = tokenizer_name
    if embodiment is not None:
        config["embodiment"] = embodiment
    (dst / "config.json").write_text(json.dumps(config, indent=4) + "\n")
    if check:
        check_loads(dst)
    return dst


def check_loads(path: str | Path) -> dict[str, int]:
    """Load ``path`` with its ``*_fc`` class and compare every weight with model.safetensors.

    Raises if a tensor is missing, unexpected or different. Returns counts for reporting.
    """
    import torch
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class
    from safetensors.torch import load_file

    path = Path(path)
    cfg = PreTrainedConfig.from_pretrained(path)
    cfg.device = "cpu"
    policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
    file_sd = load_file(str(path / "model.safetensors"))
    fixed = (
        policy._fix_pytorch_state_dict_keys(file_sd, policy.config)
        if hasattr(policy, "_fix_pytorch_state_dict_keys")
        else file_sd
    )
    fixed = {k if k.startswith("model.") else f"model.{k}": v for k, v in fixed.items()}
    model_sd = policy.state_dict()
    missing = sorted(set(model_sd) - set(fixed))
    unexpected = sorted(set(fixed) - set(model_sd))
    # Tied weights may appear under one name only in the file; they are still equal in the model.
    differ = [
        k
        for k in sorted(set(model_sd) & set(fixed))
        if not torch.equal(model_sd[k].cpu(), fixed[k].to(model_sd[k].dtype))
    ]
    if missing or unexpected or differ:
        raise WeightsNotLoadedError(
            f"{path}: weights did not load exactly: {len(missing)} missing (e.g. {missing[:3]}), "
            f"{len(unexpected)} unexpected (e.g. {unexpected[:3]}), {len(differ)} different (e.g. {differ[:3]})"
        )
    return {"tensors": len(model_sd), "parameters": sum(v.numel() for v in model_sd.values())}
