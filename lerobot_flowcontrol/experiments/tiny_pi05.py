"""A tiny real pi0.5, converted to ``pi05_fc`` and loaded: what the demo and the bench steer."""

from __future__ import annotations

from pathlib import Path

from lerobot_flowcontrol.checkpoints.convert import convert_checkpoint
from lerobot_flowcontrol.policies.pi05_fc.modeling_pi05_fc import PI05FCPolicy
from lerobot_flowcontrol.policies.tiny import save_tiny_checkpoint


def load_tiny_pi05_fc(out_dir: str | Path, seed: int = 0, device: str = "cpu"):
    """Build a tiny ``pi05`` checkpoint in ``out_dir``, convert it to ``pi05_fc`` and load it.

    Returns ``(policy, preprocessor, checkpoint_dir)``. Call inside :func:`tiny_pi_models`.
    """
    from lerobot.policies.factory import make_pre_post_processors

    out_dir = Path(out_dir)
    src = save_tiny_checkpoint(out_dir / "tiny_pi05", "pi05", seed=seed)
    dst = convert_checkpoint(src, out_dir / "tiny_pi05_fc", overwrite=True)
    policy = PI05FCPolicy.from_pretrained(dst)
    policy.config.device = device
    policy.to(device)
    pre, _ = make_pre_post_processors(
        policy.config,
        pretrained_path=str(dst),
        preprocessor_overrides={"device_processor": {"device": device}},
    )
    return policy, pre, dst
