"""Tiny but real pi0 / pi0.5 / SmolVLA models and local tokenizers, for CPUs without the Hugging Face hub.

LeRobot's PI0/PI05 classes only know the 2B/300M Gemma variants and hard-code a 2048-wide SigLIP
projection and the hub tokenizer ``google/paligemma-3b-pt-224``. :func:`tiny_pi_models` builds
LeRobot's own models at :data:`TinySpec`'s sizes for the duration of a ``with`` block, through the
same swap a config's ``backbone`` makes (:mod:`lerobot_flowcontrol.policies.backbone`), for
*parent-type* ``pi05`` / ``pi0`` checkpoints, whose configs cannot carry sizes; and
:func:`make_local_tokenizer` writes the package's word-level tokenizer (``flowcontrol:words``) to a
directory that ``AutoTokenizer.from_pretrained`` loads offline. SmolVLA needs no patch: its VLM may
be a local directory, which :func:`make_tiny_smolvlm` writes. Used by the tests, the demo and the
benchmarks.

Nothing is patched on import: only :func:`tiny_pi_models` / :func:`apply_tiny_patches` do it, when
called. Setting ``FLOWCONTROL_TINY_PI=1`` makes the plugin entry module (``lerobot_policy_flowcontrol``,
which LeRobot's CLIs import) call :func:`maybe_apply_tiny_from_env`, so ``lerobot-train`` and
``lerobot-eval`` can build and load tiny parent-type checkpoints in the tests' subprocesses.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from lerobot_flowcontrol.embodiment import PANDA

from .backbone import BackboneConfig, backbone_swaps
from .tokenizers import word_level_tokenizer

TINY_ENV_VAR = "FLOWCONTROL_TINY_PI"


#: The tiny models' sizes (about 17 M parameters, most of them PaliGemma's vocabulary).
TinySpec = BackboneConfig


def _targets():
    from lerobot.policies.pi0 import modeling_pi0
    from lerobot.policies.pi05 import modeling_pi05

    return (modeling_pi0, modeling_pi05)


def apply_tiny_patches(spec: TinySpec | None = None) -> list[tuple[object, str, object]]:
    """Shrink LeRobot's PI0/PI05 model configs; returns what to restore (see :func:`tiny_pi_models`)."""
    saved = []
    for module in _targets():
        for name, value in backbone_swaps(module, spec or TinySpec()).items():
            saved.append((module, name, getattr(module, name)))
            setattr(module, name, value)
    return saved


@contextlib.contextmanager
def tiny_pi_models(spec: TinySpec | None = None):
    """Within this block, PI0/PI05 models built by LeRobot are tiny (about 17 M parameters)."""
    spec = spec or TinySpec()
    saved = apply_tiny_patches(spec)
    try:
        yield spec
    finally:
        for module, name, value in reversed(saved):
            setattr(module, name, value)


def maybe_apply_tiny_from_env() -> None:
    if os.environ.get(TINY_ENV_VAR, "") not in ("", "0"):
        apply_tiny_patches()


def make_local_tokenizer(out_dir: str | Path) -> Path:
    """Write a word-level tokenizer (words, numbers 0-255, punctuation) that loads offline.

    It stands in for the PaliGemma tokenizer: it has the tokens pi0.5's prompt
    (``Task: ..., State: 12 34 ...;\\nAction: ``) needs and ids well below Gemma's vocabulary.
    """
    out_dir = Path(out_dir)
    if (out_dir / "tokenizer.json").exists():
        return out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    word_level_tokenizer().save_pretrained(str(out_dir))
    return out_dir


def make_tiny_smolvlm(out_dir: str | Path, image_size: int = 64) -> Path:
    """Write a tiny SmolVLM2 directory (config, processor, tokenizer) that SmolVLA loads offline as
    its ``vlm_model_name`` (with ``load_vlm_weights=False``: SmolVLA builds the VLM from the config).

    All transformers' own classes: a ``SmolVLMConfig`` with a 64-wide 2-layer llama text model and a
    32-wide 1-layer vision tower, a word-level tokenizer whose extra special tokens give the image
    token ids SmolVLA reads, and a ``SmolVLMProcessor`` that does not split images.
    """
    from transformers import SmolVLMConfig, SmolVLMImageProcessor, SmolVLMProcessor
    from transformers.models.smolvlm.video_processing_smolvlm import SmolVLMVideoProcessor

    out_dir = Path(out_dir)
    if (out_dir / "processor_config.json").exists():
        return out_dir
    fast = word_level_tokenizer(
        {
            "image_token": "<image>",
            "fake_image_token": "<fake_token_around_image>",
            "global_image_token": "<global-img>",
            "end_of_utterance_token": "<end_of_utterance>",
        }
    )
    vocab = fast.get_vocab()
    config = SmolVLMConfig(
        text_config={
            "model_type": "llama",
            "hidden_size": 64,
            "intermediate_size": 128,
            "num_hidden_layers": 2,
            "num_attention_heads": 4,
            "num_key_value_heads": 2,
            "head_dim": 16,
            "vocab_size": len(vocab),
            "max_position_embeddings": 512,
        },
        vision_config={
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
            "image_size": image_size,
            "patch_size": 16,
        },
        image_token_id=vocab["<image>"],
        scale_factor=2,
        vocab_size=len(vocab),
    )
    images = SmolVLMImageProcessor(
        do_image_splitting=False,
        size={"longest_edge": image_size},
        max_image_size={"longest_edge": image_size},
    )
    processor = SmolVLMProcessor(
        image_processor=images, tokenizer=fast, video_processor=SmolVLMVideoProcessor(), image_seq_len=4
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    config.save_pretrained(out_dir)
    processor.save_pretrained(out_dir)
    return out_dir


def make_tiny_smolvla_config(vlm_dir: str | Path, policy_type: str = "smolvla", **kwargs):
    """Config of a real LeRobot SmolVLA (or ``smolvla_fc``) on the tiny VLM of :func:`make_tiny_smolvlm`."""
    from lerobot.configs import PreTrainedConfig

    import lerobot_flowcontrol.policies  # noqa: F401  (registers smolvla_fc)

    inputs, outputs = tiny_features(8, 8, 32, cameras=CAMERA_KEYS[:1])
    defaults = {
        "chunk_size": 16,
        "n_action_steps": 8,
        "resize_imgs_with_padding": (64, 64),
        "num_vlm_layers": 2,
        "tokenizer_max_length": 16,
    }
    return PreTrainedConfig.get_choice_class(policy_type)(
        input_features=inputs,
        output_features=outputs,
        vlm_model_name=str(vlm_dir),
        load_vlm_weights=False,
        device="cpu",
        **{**defaults, **kwargs},
    )


def save_tiny_smolvla_checkpoint(
    out_dir: str | Path, vlm_dir: str | Path, seed: int = 0, **config_kwargs
) -> Path:
    """A tiny *parent-type* ``smolvla`` checkpoint with processors and stats, like a hub one."""
    import torch
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy

    cfg = make_tiny_smolvla_config(vlm_dir, **config_kwargs)
    torch.manual_seed(seed)
    policy = SmolVLAPolicy(cfg)
    pre, post = make_pre_post_processors(cfg, dataset_stats=tiny_stats())
    out_dir = Path(out_dir)
    policy.save_pretrained(out_dir)
    pre.save_pretrained(out_dir)
    post.save_pretrained(out_dir)
    return out_dir


# -- tiny policies and checkpoints ----------------------------------------------------------------

CAMERA_KEYS = ("observation.images.scene", "observation.images.wrist")


def tiny_features(action_dim: int = 8, state_dim: int = 8, image_size: int = 32, cameras=CAMERA_KEYS):
    from lerobot.configs import FeatureType, PolicyFeature

    inputs = {k: PolicyFeature(type=FeatureType.VISUAL, shape=(3, image_size, image_size)) for k in cameras}
    inputs["observation.state"] = PolicyFeature(type=FeatureType.STATE, shape=(state_dim,))
    outputs = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,))}
    return inputs, outputs


def tiny_stats(action_dim: int = 8, state_dim: int = 8, action_scale: float = 0.5):
    """Quantile/mean-std stats of the kind a DROID-like joint-velocity dataset has."""
    import torch

    def entry(dim, scale):
        lo = -scale * torch.ones(dim)
        hi = scale * torch.ones(dim)
        return {
            "min": 1.5 * lo,
            "max": 1.5 * hi,
            "mean": torch.zeros(dim),
            "std": scale / 2 * torch.ones(dim),
            "q01": lo,
            "q99": hi,
            "q10": 0.6 * lo,
            "q90": 0.6 * hi,
        }

    return {"action": entry(action_dim, action_scale), "observation.state": entry(state_dim, 1.0)}


def make_tiny_config(
    policy_type: str = "pi05",
    *,
    action_dim: int = 8,
    state_dim: int = 8,
    image_size: int = 32,
    chunk_size: int = 16,
    n_action_steps: int = 8,
    tokenizer_name: str | None = None,
    **kwargs,
):
    """Config of a real LeRobot pi0/pi0.5 (or ``*_fc``) at tiny size (build it inside :func:`tiny_pi_models`)."""
    from lerobot.configs import PreTrainedConfig

    import lerobot_flowcontrol.policies  # noqa: F401  (registers the *_fc types)

    inputs, outputs = tiny_features(action_dim, state_dim, image_size)
    cls = PreTrainedConfig.get_choice_class(policy_type)
    extra = {"tokenizer_name": tokenizer_name} if tokenizer_name and policy_type.endswith("_fc") else {}
    return cls(
        input_features=inputs,
        output_features=outputs,
        chunk_size=chunk_size,
        n_action_steps=n_action_steps,
        image_resolution=(image_size, image_size),
        device="cpu",
        **extra,
        **{"tokenizer_max_length": 48, **kwargs},
    )


def save_tiny_checkpoint(
    out_dir: str | Path,
    policy_type: str = "pi05",
    *,
    seed: int = 0,
    tokenizer_dir: str | Path | None = None,
    **config_kwargs,
) -> Path:
    """Build and save a tiny *parent-type* (``pi05`` / ``pi0``) checkpoint with processors and stats.

    The result looks like a hub pi0/pi0.5 checkpoint (config.json, model.safetensors,
    policy_{pre,post}processor*), except that its tokenizer is the local one.
    """
    import torch
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    out_dir = Path(out_dir)
    tokenizer_dir = make_local_tokenizer(tokenizer_dir or out_dir.parent / "tiny_tokenizer")
    with tiny_pi_models():
        torch.manual_seed(seed)
        fc_type = policy_type if policy_type.endswith("_fc") else policy_type + "_fc"
        # Processors are made through the *_fc factory (local tokenizer), then saved unchanged.
        fc_cfg = make_tiny_config(fc_type, tokenizer_name=str(tokenizer_dir), **config_kwargs)
        pre, post = make_pre_post_processors(
            fc_cfg,
            dataset_stats=tiny_stats(
                fc_cfg.output_features["action"].shape[0], fc_cfg.input_features["observation.state"].shape[0]
            ),
        )
        cfg = make_tiny_config(policy_type, **config_kwargs) if not policy_type.endswith("_fc") else fc_cfg
        policy = get_policy_class(policy_type)(cfg)
        policy.save_pretrained(out_dir)
        pre.save_pretrained(out_dir)
        post.save_pretrained(out_dir)
    return out_dir


def tiny_observation(
    batch_size: int = 1,
    state_dim: int = 8,
    image_size: int = 32,
    seed: int = 0,
    task: str = "put the block in the hole",
):
    """A raw observation batch (images in [0, 1], state, task) for the tiny policies."""
    import torch

    g = torch.Generator().manual_seed(seed)
    obs = {k: torch.rand(batch_size, 3, image_size, image_size, generator=g) for k in CAMERA_KEYS}
    obs["observation.state"] = torch.rand(batch_size, state_dim, generator=g) * 2 - 1
    obs["task"] = [task] * batch_size
    return obs


def make_tiny_dataset(
    root: str | Path,
    repo_id: str = "local/tiny_fc",
    episodes: int = 2,
    frames: int = 12,
    image_size: int = 32,
    action_dim: int = 8,
    state_dim: int = 8,
    fps: int = PANDA.control_hz,
    seed: int = 0,
):
    """A small LeRobotDataset (v3, images stored as images) with the tiny policies' features."""
    import numpy as np
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        k: {"dtype": "image", "shape": (image_size, image_size, 3), "names": ["height", "width", "channels"]}
        for k in CAMERA_KEYS
    }
    features["observation.state"] = {"dtype": "float32", "shape": (state_dim,), "names": None}
    features["action"] = {"dtype": "float32", "shape": (action_dim,), "names": None}
    ds = LeRobotDataset.create(repo_id=repo_id, fps=fps, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        for _ in range(frames):
            frame = {
                k: rng.integers(0, 255, (image_size, image_size, 3), dtype=np.uint8) for k in CAMERA_KEYS
            }
            frame["observation.state"] = rng.uniform(-1, 1, state_dim).astype(np.float32)
            frame["action"] = rng.uniform(-0.5, 0.5, action_dim).astype(np.float32)
            frame["task"] = "put the block in the hole"
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return ds
