"""The sizes of a pi0 / pi0.5 backbone, saved with the checkpoint, for models smaller than PaliGemma.

LeRobot's PI0/PI05 classes know only the ``gemma_2b`` / ``gemma_300m`` variants, and
``PaliGemmaWithExpertModel`` hard-codes PaliGemma's SigLIP (a 2048-wide projection, a 4304-wide
MLP) and its 257,152-token vocabulary. A model trained from scratch on a CPU is a few MB and its
tokenizer has a few hundred tokens, so these sizes are fields of the ``pi05_fc`` / ``pi0_fc`` config
(``--policy.backbone.*``, saved in ``config.json``) and :func:`backbone_sizes` applies them while
the parent class builds its model: it swaps, for that block only, the module's ``get_gemma_config``
and the two model classes it instantiates for ones that first set the sizes on the Hugging Face
configs LeRobot made. Everything LeRobot builds stays its own class; a config with no
``backbone`` builds exactly the parent's model.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

from lerobot_flowcontrol.core.errors import InvalidInputError

__all__ = ["BackboneConfig", "backbone_sizes", "backbone_swaps"]


@dataclass
class BackboneConfig:
    """Gemma (the VLM and its action expert) and SigLIP sizes, and the vocabulary.

    Attributes:
        width / depth / mlp_dim: the VLM's Gemma (``paligemma_variant``).
        expert_width / expert_mlp_dim: the action expert's (``action_expert_variant``); None: as the
            VLM. Depth and the attention layout are shared: pi0's experts attend layer by layer.
        num_heads / num_kv_heads / head_dim: attention layout of both (LeRobot's training path
            assumes 8 heads).
        vision_width / vision_depth / vision_heads / vision_mlp / patch_size: SigLIP's; its projector
            lands in the VLM's width.
        vocab_size: the token embedding's rows; None keeps PaliGemma's 257,152. Set it to the
            tokenizer's size (``len(tokenizer)``) when the tokenizer is a small local one.
    """

    width: int = 64
    depth: int = 2
    mlp_dim: int = 128
    expert_width: int | None = None
    expert_mlp_dim: int | None = None
    num_heads: int = 8
    num_kv_heads: int = 1
    head_dim: int = 16
    vision_width: int = 32
    vision_depth: int = 1
    vision_heads: int = 2
    vision_mlp: int = 64
    patch_size: int = 8
    vocab_size: int | None = None

    def validate(self) -> None:
        for name in ("width", "depth", "mlp_dim", "num_heads", "num_kv_heads", "head_dim", "vision_width"):
            if getattr(self, name) <= 0:
                raise InvalidInputError(
                    f"--policy.backbone.{name} must be positive, got {getattr(self, name)}"
                )
        if self.num_heads % self.num_kv_heads:
            raise InvalidInputError("--policy.backbone.num_heads must be a multiple of num_kv_heads")
        if self.vision_width % self.vision_heads:
            raise InvalidInputError("--policy.backbone.vision_width must be a multiple of vision_heads")
        if self.vocab_size is not None and self.vocab_size < 8:
            raise InvalidInputError(
                f"--policy.backbone.vocab_size={self.vocab_size} is smaller than any tokenizer: set it to "
                "len(tokenizer), or leave it out for PaliGemma's vocabulary"
            )


def _gemma_config_fn(module, cfg: BackboneConfig):
    def get_gemma_config(variant: str):
        if variant == "gemma_2b":
            width, mlp = cfg.width, cfg.mlp_dim
        elif variant == "gemma_300m":
            width, mlp = cfg.expert_width or cfg.width, cfg.expert_mlp_dim or cfg.mlp_dim
        else:
            raise InvalidInputError(f"Unknown variant: {variant}")
        return module.GemmaConfig(
            width=width,
            depth=cfg.depth,
            mlp_dim=mlp,
            num_heads=cfg.num_heads,
            num_kv_heads=cfg.num_kv_heads,
            head_dim=cfg.head_dim,
        )

    return get_gemma_config


def _sized_vlm(real, cfg: BackboneConfig):
    def build(config):
        vision = config.vision_config
        vision.hidden_size = cfg.vision_width
        vision.num_hidden_layers = cfg.vision_depth
        vision.num_attention_heads = cfg.vision_heads
        vision.intermediate_size = cfg.vision_mlp
        vision.patch_size = cfg.patch_size
        # LeRobot sets 2048 (PaliGemma's text width); the projector must land in this VLM's width.
        vision.projection_dim = config.projection_dim = cfg.width
        config.text_config.num_image_tokens = (vision.image_size // vision.patch_size) ** 2
        if cfg.vocab_size is not None:
            config.text_config.vocab_size = cfg.vocab_size
            # Out of the vocabulary, as LeRobot's 257152 is: images are embedded apart from tokens.
            config.image_token_index = cfg.vocab_size
        return real(config=config)

    return build


def _sized_expert(real, cfg: BackboneConfig):
    def build(config):
        if cfg.vocab_size is not None:  # the expert's embedding is dropped; its lm_head stays
            config.vocab_size = cfg.vocab_size
        return real(config=config)

    return build


def backbone_swaps(module, cfg: BackboneConfig) -> dict[str, object]:
    """The module attributes that make ``module`` (``modeling_pi0`` or ``modeling_pi05``) build
    ``cfg``'s sizes, by name (the values wrap the module's current ones)."""
    cfg.validate()
    return {
        "get_gemma_config": _gemma_config_fn(module, cfg),
        "PaliGemmaForConditionalGenerationWithPiGemma": _sized_vlm(
            module.PaliGemmaForConditionalGenerationWithPiGemma, cfg
        ),
        "PiGemmaForCausalLM": _sized_expert(module.PiGemmaForCausalLM, cfg),
    }


@contextlib.contextmanager
def backbone_sizes(module, cfg: BackboneConfig | None):
    """Within this block, ``module`` (``modeling_pi0`` or ``modeling_pi05``) builds ``cfg``'s sizes;
    ``cfg=None`` changes nothing. Not for two threads at once: the swap is of module attributes."""
    if cfg is None:
        yield
        return
    swaps = backbone_swaps(module, cfg)
    saved = {name: getattr(module, name) for name in swaps}
    for name, value in swaps.items():
        setattr(module, name, value)
    try:
        yield
    finally:
        for name, value in saved.items():
            setattr(module, name, value)
