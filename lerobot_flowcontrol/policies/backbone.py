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

``number_embedding="fourier"`` gives the prompt's number tokens (pi0.5's state bins 0-255) fixed
Fourier-feature rows of their bin's value (:func:`fix_number_embeddings`). A pretrained VLM knows
that 127 lies next to 128; a vocabulary learned from scratch treats the bins as unrelated symbols
and must see every bin of every object's position to place it, which a few hundred demonstrations
do not show.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

from lerobot_flowcontrol.core.errors import InvalidInputError

__all__ = [
    "NUMBER_EMBEDDINGS",
    "STATE_BINS",
    "BackboneConfig",
    "backbone_sizes",
    "backbone_swaps",
    "fix_number_embeddings",
    "fourier_number_rows",
]

#: ``learned``: the number tokens are rows like any other; ``fourier``: fixed rows of their value.
NUMBER_EMBEDDINGS = ("learned", "fourier")
#: pi0.5 discretises each normalised state dim into this many bins over [-1, 1] (``processor_pi05``).
STATE_BINS = 256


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
        number_embedding: ``learned`` (every row trained) or ``fourier`` (the tokens "0"-"255" get
            fixed rows of sines and cosines of their bin's value, so nearby bins embed nearby; needs
            a tokenizer with one token per number, such as ``flowcontrol:words``).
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
    number_embedding: str = "learned"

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
        if self.number_embedding not in NUMBER_EMBEDDINGS:
            raise InvalidInputError(
                f"--policy.backbone.number_embedding={self.number_embedding!r}: choose one of {list(NUMBER_EMBEDDINGS)}"
            )
        if self.number_embedding == "fourier" and self.width % 2:
            raise InvalidInputError("--policy.backbone.number_embedding=fourier needs an even width")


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


def fourier_number_rows(width: int, bins: int = STATE_BINS):
    """``bins x width`` rows: sines and cosines of each bin centre's value in [-1, 1], at
    ``width / 2`` log-spaced frequencies from half a period over the range up to one period per four
    bins; each sine-cosine pair has unit norm, so a row's RMS is 1/sqrt(2). A bin and its neighbour
    share most of their row (cosine 0.88 at width 128), and the fastest pairs still tell them apart."""
    import torch

    values = (torch.arange(bins, dtype=torch.float64) + 0.5) * (2.0 / bins) - 1.0
    pairs = width // 2
    freqs = torch.logspace(math.log10(0.5), math.log10(bins / 4), pairs, dtype=torch.float64)
    phase = math.pi * values[:, None] * freqs[None, :]
    return torch.cat([phase.sin(), phase.cos()], dim=1).float()


def fix_number_embeddings(embedding, token_ids: list[int]) -> None:
    """Write :func:`fourier_number_rows` into ``embedding``'s rows ``token_ids`` (the tokens of the
    bins 0..255, in order), multiplied by the other rows' standard deviation, and keep them out of
    training: their gradient is zeroed. AdamW's decoupled weight decay still shrinks them, all by the
    same factor (pi0.5's preset: about 1% over 10,000 steps), so their directions stay as written.
    A frozen embedding (``train_expert_only``) gets no gradient to zero."""
    import torch

    weight = embedding.weight
    ids = torch.as_tensor(token_ids, dtype=torch.long, device=weight.device)
    if ids.numel() != STATE_BINS or len(set(token_ids)) != STATE_BINS:
        raise InvalidInputError(
            f"number_embedding=fourier needs {STATE_BINS} distinct ids, for the tokens '0'-'{STATE_BINS - 1}', "
            f"got {ids.numel()} ({len(set(token_ids))} distinct)"
        )
    if int(ids.max()) >= weight.shape[0]:
        raise InvalidInputError(
            f"the token id {int(ids.max())} is outside the embedding's {weight.shape[0]} rows: set "
            "--policy.backbone.vocab_size to len(tokenizer)"
        )
    others = torch.ones(weight.shape[0], dtype=torch.bool, device=weight.device)
    others[ids] = False
    scale = weight.detach()[others].std() if bool(others.any()) else weight.detach().std()
    rows = fourier_number_rows(weight.shape[1]).to(weight.device, weight.dtype)
    with torch.no_grad():
        weight[ids] = rows * scale
    if weight.requires_grad:
        mask = others[:, None]
        weight.register_hook(lambda grad: grad * mask.to(grad))
