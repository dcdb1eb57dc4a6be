"""Checkpoints shipped inside the package (``lerobot-flowcontrol checkpoint NAME`` prints the path)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).parent / "assets" / "checkpoints"


def available_checkpoints() -> list[str]:
    if not ROOT.is_dir():
        return []
    return sorted(p.name for p in ROOT.iterdir() if (p / "config.json").is_file())


def checkpoint_path(name: str) -> Path:
    path = ROOT / name
    if not (path / "config.json").is_file():
        have = ", ".join(available_checkpoints()) or "none"
        raise FileNotFoundError(f"no shipped checkpoint named {name!r} (shipped: {have})")
    return path


def run_checkpoints(run_dir: str | Path, from_step: int = 0) -> list[Path]:
    """The ``pretrained_model`` folders a ``lerobot-train`` run saved at step >= ``from_step``, in step order."""
    ckpts = Path(run_dir) / "checkpoints"
    if not ckpts.is_dir():
        raise FileNotFoundError(f"{run_dir} has no checkpoints/ folder: pass a lerobot-train --output_dir")
    found = sorted((int(p.name), p / "pretrained_model") for p in ckpts.iterdir()
                   if p.name.isdigit() and (p / "pretrained_model" / "model.safetensors").is_file())
    kept = [p for step, p in found if step >= from_step]
    if not kept:
        steps = ", ".join(str(s) for s, _ in found) or "none"
        raise FileNotFoundError(f"no checkpoint of {run_dir} at step >= {from_step} (saved steps: {steps}); "
                                "train with a smaller --save_freq or lower --from-step")
    return kept


def average_checkpoints(paths: list[str | Path], out: str | Path, overwrite: bool = False) -> Path:
    """Write a checkpoint whose weights are the mean of ``paths``' weights (stochastic weight averaging).

    Why: on two_block the minority mode's share at the start state wanders from checkpoint to
    checkpoint of one run (1-18% left at steps 1000-9000) and the last one settles on the majority
    (2% left); the mean of the weights over steps 6000-10000 keeps the left mode (16-18% of closed-
    loop episodes, README). Config, processors (the normaliser stats) and train config are copied
    from the last path, so all paths must come from one run.
    """
    import shutil

    import torch
    from safetensors.torch import load_file, save_file

    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise ValueError(f"averaging needs at least 2 checkpoints, got {len(paths)}")
    for p in paths:
        if not (p / "model.safetensors").is_file():
            raise FileNotFoundError(f"{p} has no model.safetensors: pass pretrained_model folders")
    configs = {(p / "config.json").read_text() for p in paths}
    if len(configs) != 1:
        raise ValueError("the checkpoints have different config.json files: average checkpoints of one training run")
    out = Path(out)
    if out.exists():
        if not overwrite:
            raise FileExistsError(f"{out} exists; pass --overwrite to replace it")
        shutil.rmtree(out)
    states = [load_file(p / "model.safetensors") for p in paths]
    mean = {}
    for k, v in states[0].items():
        vals = [s.get(k) for s in states]
        if any(x is None or x.shape != v.shape for x in vals):
            raise ValueError(f"tensor {k!r} is missing or has another shape in some checkpoint")
        if v.is_floating_point():
            mean[k] = (torch.stack([x.double() for x in vals]).mean(0)).to(v.dtype).contiguous()
        elif all(torch.equal(x, v) for x in vals):
            mean[k] = v
        else:
            raise ValueError(f"non-float tensor {k!r} differs between checkpoints: cannot average it")
    if set().union(*states) != set(states[0]):
        raise ValueError("the checkpoints hold different tensors: average checkpoints of one training run")
    shutil.copytree(paths[-1], out)
    save_file(mean, out / "model.safetensors")
    return out
