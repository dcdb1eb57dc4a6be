"""The tokenizers the package ships, known to preprocessors by name (``flowcontrol:words``).

A checkpoint whose preprocessor names one loads in any process and on any machine, with no
directory to carry: :class:`PackagedTokenizerProcessorStep` (registered as
``flowcontrol_tokenizer_processor``) is LeRobot's tokenizer step that also resolves these names.
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot_flowcontrol.core.errors import InvalidInputError

from .backbone import STATE_BINS

_WORDS = [
    "task",
    "state",
    "action",
    "put",
    "the",
    "block",
    "in",
    "hole",
    "pick",
    "place",
    "red",
    "black",
    "yellow",
    "blue",
    "green",
    "marker",
    "bowl",
    "stack",
    "cups",
    "cup",
    "left",
    "right",
    "up",
    "down",
    "move",
    "grasp",
    "open",
    "close",
    "gripper",
    "robot",
    "arm",
    "and",
    "a",
    "to",
    "of",
    "on",
]


def word_level_tokenizer(extra_special_tokens: dict[str, str] | None = None):
    """The package's word-level tokenizer (``flowcontrol:words``; shipped checkpoints' token ids
    depend on this vocabulary and its order: leave both as they are). Words, numbers 0-255 and punctuation; ``extra_special_tokens`` (name -> token) join the
    vocabulary after the four specials and become the tokenizer's ``<name>_id`` attributes."""
    from tokenizers import Tokenizer, models, normalizers, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    specials = ["<pad>", "<eos>", "<bos>", "<unk>", *(extra_special_tokens or {}).values()]
    vocab_list = specials + [str(i) for i in range(STATE_BINS)] + _WORDS + list(",;:.!?\n")
    vocab = {tok: i for i, tok in enumerate(dict.fromkeys(vocab_list))}
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tok.normalizer = normalizers.Lowercase()
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [
            pre_tokenizers.WhitespaceSplit(),
            pre_tokenizers.Punctuation(),
            pre_tokenizers.Digits(individual_digits=False),
        ]
    )
    extra = {"extra_special_tokens": extra_special_tokens} if extra_special_tokens else {}
    return PreTrainedTokenizerFast(
        tokenizer_object=tok,
        pad_token="<pad>",
        eos_token="<eos>",
        bos_token="<bos>",
        unk_token="<unk>",
        **extra,
    )


#: Tokenizers that ship with the package, by the name a preprocessor saves: a checkpoint trained
#: with one loads in any process and on any machine, with no directory to carry.
PACKAGED_TOKENIZER_PREFIX = "flowcontrol:"
PACKAGED_TOKENIZERS = ("flowcontrol:words",)


def packaged_tokenizer(name: str):
    """The tokenizer a packaged name stands for (``flowcontrol:words``: the word-level tokenizer
    of :func:`lerobot_flowcontrol.policies.tiny.make_local_tokenizer`)."""
    if name not in PACKAGED_TOKENIZERS:
        raise InvalidInputError(
            f"no packaged tokenizer {name!r}: the package ships {list(PACKAGED_TOKENIZERS)}"
        )
    return word_level_tokenizer()


def packaged_tokenizer_step():
    from lerobot.processor import ProcessorStepRegistry
    from lerobot.processor.tokenizer_processor import TokenizerProcessorStep

    name = "flowcontrol_tokenizer_processor"
    if name in ProcessorStepRegistry.list():
        return ProcessorStepRegistry.get(name)

    @ProcessorStepRegistry.register(name=name)
    @dataclass
    class PackagedTokenizerProcessorStep(TokenizerProcessorStep):
        """LeRobot's tokenizer step that also knows the package's tokenizers by name."""

        def __post_init__(self):
            if self.tokenizer is None and (self.tokenizer_name or "").startswith(PACKAGED_TOKENIZER_PREFIX):
                self.input_tokenizer = packaged_tokenizer(self.tokenizer_name)
            else:
                super().__post_init__()

        def save_artifacts(self, save_directory):
            # A packaged tokenizer is saved by its name (it ships with the package); LeRobot 0.7
            # would otherwise write it out as an artifact and replace the name with its path.
            if self.tokenizer is None and (self.tokenizer_name or "").startswith(PACKAGED_TOKENIZER_PREFIX):
                return {}
            return super().save_artifacts(save_directory)

    return PackagedTokenizerProcessorStep


def number_token_ids(tokenizer_name: str, count: int) -> list[int]:
    """The ids of the tokens "0" .. str(count - 1) in ``tokenizer_name`` (a packaged name or a local
    directory), each of which must be a single token."""
    if tokenizer_name.startswith(PACKAGED_TOKENIZER_PREFIX):
        tokenizer = packaged_tokenizer(tokenizer_name)
    else:
        from transformers import AutoTokenizer

        tokenizer = AutoTokenizer.from_pretrained(tokenizer_name)
    ids = []
    for number in range(count):
        encoded = tokenizer.encode(str(number), add_special_tokens=False)
        if len(encoded) != 1:
            raise InvalidInputError(
                f"the tokenizer {tokenizer_name!r} splits {number} into {len(encoded)} tokens; "
                "--policy.backbone.number_embedding=fourier needs one token per number: use "
                "--policy.tokenizer_name=flowcontrol:words, or number_embedding=learned"
            )
        if encoded[0] == tokenizer.unk_token_id:
            raise InvalidInputError(
                f"the tokenizer {tokenizer_name!r} has no token for {number}; --policy.backbone."
                "number_embedding=fourier needs the numbers 0-255 in its vocabulary (flowcontrol:words has them)"
            )
        ids.append(encoded[0])
    return ids
