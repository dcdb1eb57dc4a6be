"""Processors of ``smallflow_fc``: LeRobot's default policy steps (normalise in, unnormalise out)."""

from __future__ import annotations

from lerobot.processor import make_default_policy_processor_steps, make_policy_processor_pipelines

from .configuration_smallflow_fc import SmallFlowFCConfig


def make_smallflow_fc_pre_post_processors(config: SmallFlowFCConfig, dataset_stats=None):
    steps = make_default_policy_processor_steps(config, dataset_stats)
    return make_policy_processor_pipelines(
        input_steps=[steps.rename_observations, steps.add_batch_dim, steps.normalize, steps.to_device],
        output_steps=[steps.unnormalize, steps.to_cpu],
    )
