"""Processors of ``smolvla_fc``: exactly SmolVLA's (its VLM's tokenizer, ``vlm_model_name``)."""

from __future__ import annotations

from lerobot.policies.smolvla.processor_smolvla import make_smolvla_pre_post_processors

from .configuration_smolvla_fc import SmolVLAFCConfig


def make_smolvla_fc_pre_post_processors(config: SmolVLAFCConfig, dataset_stats=None):
    return make_smolvla_pre_post_processors(config, dataset_stats=dataset_stats)
