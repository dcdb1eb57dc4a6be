"""GPU memory a pi0.5 / pi0 training process needs, estimated from LeRobot's own model.

Builds LeRobot's ``PI05Pytorch`` / ``PI0Pytorch`` at full size on PyTorch's ``meta`` device (no
memory, no weights, no hub) for each ``dtype`` and ``train_expert_only`` setting, and counts what
AdamW training holds per process: the weights in their dtypes, a gradient per trained weight (the
unused language-model heads get none), and
AdamW's two moments (in the weight's dtype, as ``torch.optim.AdamW`` keeps them). Activations,
the CUDA context and the allocator's slack come on top and depend on the batch; a GPU run measures
them (``torch.cuda.max_memory_allocated``). Under DDP (``accelerate launch --multi_gpu``) every
GPU holds all of this: more GPUs multiply the batch, not the memory per GPU.

    python scripts/estimate_memory.py            # pi05
    python scripts/estimate_memory.py --policy pi0
"""

from __future__ import annotations

import argparse

GB = 1e9


def estimate(policy: str, dtype: str, train_expert_only: bool) -> dict:
    import torch

    if policy == "pi05":
        from lerobot.policies.pi05.configuration_pi05 import PI05Config as Config
        from lerobot.policies.pi05.modeling_pi05 import PI05Pytorch as Model
    else:
        from lerobot.policies.pi0.configuration_pi0 import PI0Config as Config
        from lerobot.policies.pi0.modeling_pi0 import PI0Pytorch as Model
    cfg = Config(device="cpu", dtype=dtype, train_expert_only=train_expert_only)
    with torch.device("meta"):
        model = Model(cfg)
    params = list(model.parameters())
    # The language-model heads are built but never in the flow loss: no gradient, no AdamW state.
    trainable = [p for n, p in model.named_parameters() if p.requires_grad and "lm_head" not in n]
    weights = sum(p.numel() * p.element_size() for p in params)
    grads = sum(p.numel() * p.element_size() for p in trainable)
    return {
        "policy": policy,
        "dtype": dtype,
        "train_expert_only": train_expert_only,
        "parameters": sum(p.numel() for p in params),
        "trainable": sum(p.numel() for p in trainable),
        "weights_gb": weights / GB,
        "grads_gb": grads / GB,
        "adamw_gb": 2 * grads / GB,
        "total_gb": (weights + 3 * grads) / GB,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--policy", choices=["pi05", "pi0"], default="pi05")
    args = parser.parse_args()
    print(
        "| policy | dtype | train_expert_only | parameters | trainable | weights GB | grads GB | AdamW GB | "
        "total GB (estimated, before activations) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for dtype in ("bfloat16", "float32"):
        for expert_only in (True, False):
            r = estimate(args.policy, dtype, expert_only)
            print(
                f"| {r['policy']} | {dtype} | {str(expert_only).lower()} | {r['parameters'] / 1e9:.2f} B | "
                f"{r['trainable'] / 1e9:.2f} B | {r['weights_gb']:.1f} | {r['grads_gb']:.1f} | "
                f"{r['adamw_gb']:.1f} | {r['total_gb']:.1f} |"
            )


if __name__ == "__main__":
    main()
