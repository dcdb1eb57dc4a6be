"""Stochastic weight averaging of one ``lerobot-train`` run's checkpoints (``average-checkpoints``)."""

from __future__ import annotations

import json
from pathlib import Path

from lerobot_flowcontrol.core.errors import InputNotFoundError, InvalidInputError, OutputExistsError


def run_checkpoints(run_dir: str | Path, from_step: int = 0) -> list[Path]:
    """The ``pretrained_model`` folders a ``lerobot-train`` run saved at step >= ``from_step``, in step order."""
    from huggingface_hub.constants import SAFETENSORS_SINGLE_FILE
    from lerobot.utils.constants import CHECKPOINTS_DIR, PRETRAINED_MODEL_DIR

    ckpts = Path(run_dir) / CHECKPOINTS_DIR
    if not ckpts.is_dir():
        raise InputNotFoundError(
            f"{run_dir} has no {CHECKPOINTS_DIR}/ folder: pass a lerobot-train --output_dir"
        )
    found = sorted(
        (int(p.name), p / PRETRAINED_MODEL_DIR)
        for p in ckpts.iterdir()
        if p.name.isdigit() and (p / PRETRAINED_MODEL_DIR / SAFETENSORS_SINGLE_FILE).is_file()
    )
    kept = [p for step, p in found if step >= from_step]
    if not kept:
        steps = ", ".join(str(s) for s, _ in found) or "none"
        raise InputNotFoundError(
            f"no checkpoint of {run_dir} at step >= {from_step} (saved steps: {steps}); "
            "train with a smaller --save_freq or lower --from-step"
        )
    return kept


def _architecture(config_file: Path) -> str:
    config = json.loads(config_file.read_text())
    config.pop("pretrained_path", None)
    return json.dumps(config, sort_keys=True)


def average_checkpoints(paths: list[str | Path], out: str | Path, overwrite: bool = False) -> Path:
    """Write a checkpoint whose weights are the mean of ``paths``' weights (stochastic weight averaging).

    Why: on two_block the minority mode's share at the start state wanders from checkpoint to
    checkpoint of one run and the last one settles on the majority; the mean of the weights over
    the run's second half keeps the minority mode (docs/smallflow-model-card.md). Config,
    processors (the normaliser stats), train config and non-float tensors (counters such as BatchNorm's ``num_batches_tracked``) come from
    the last path, so all paths must come from one run.
    """
    import shutil

    import torch
    from huggingface_hub.constants import CONFIG_NAME, SAFETENSORS_SINGLE_FILE
    from safetensors.torch import load_file, save_file

    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise InvalidInputError(f"averaging needs at least 2 checkpoints, got {len(paths)}")
    for p in paths:
        if not (p / SAFETENSORS_SINGLE_FILE).is_file():
            raise InputNotFoundError(f"{p} has no {SAFETENSORS_SINGLE_FILE}: pass pretrained_model folders")
    # One config means one architecture: the same tensor names and shapes in every checkpoint.
    # `--resume=true` sets `pretrained_path` in the checkpoints it writes; a resumed run is still one run.
    if len({_architecture(p / CONFIG_NAME) for p in paths}) != 1:
        raise InvalidInputError(
            f"the checkpoints have different {CONFIG_NAME} files: average checkpoints of one training run"
        )
    out = Path(out)
    if out.exists():
        if not overwrite:
            raise OutputExistsError(f"{out} exists; pass --overwrite to replace it")
        shutil.rmtree(out)
    states = [load_file(p / SAFETENSORS_SINGLE_FILE) for p in paths]
    mean = {
        k: torch.stack([s[k].double() for s in states]).mean(0).to(v.dtype).contiguous()
        if v.is_floating_point()
        else v
        for k, v in states[-1].items()
    }
    shutil.copytree(paths[-1], out)
    save_file(mean, out / SAFETENSORS_SINGLE_FILE)
    return out
