"""Processors of ``pi0_fc``: exactly pi0's, with a configurable tokenizer."""

from __future__ import annotations

from lerobot.policies.pi0 import processor_pi0

from ..common import tokenizer_override
from .configuration_pi0_fc import PI0FCConfig


def make_pi0_fc_pre_post_processors(config: PI0FCConfig, dataset_stats=None):
    with tokenizer_override(processor_pi0, config.tokenizer_name):
        return processor_pi0.make_pi0_pre_post_processors(config, dataset_stats=dataset_stats)
