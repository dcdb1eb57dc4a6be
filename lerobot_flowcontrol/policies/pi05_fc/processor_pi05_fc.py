"""Processors of ``pi05_fc``: exactly pi0.5's, with a configurable tokenizer."""

from __future__ import annotations

from lerobot.policies.pi05 import processor_pi05

from ..common import tokenizer_override
from .configuration_pi05_fc import PI05FCConfig


def make_pi05_fc_pre_post_processors(config: PI05FCConfig, dataset_stats=None):
    with tokenizer_override(processor_pi05, config.tokenizer_name):
        return processor_pi05.make_pi05_pre_post_processors(config, dataset_stats=dataset_stats)
