"""``smolvla_fc``: LeRobot's SmolVLA with flow-control steering. Loads every ``smolvla`` checkpoint.

SmolVLA's tokenizer and image processor are its VLM's (``vlm_model_name``, a hub id or a local
directory); ``tokenizer_name`` of the flow-control fields is not used by this type.
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.policies.smolvla.configuration_smolvla import SmolVLAConfig

from ..common import FlowControlFields


@PreTrainedConfig.register_subclass("smolvla_fc")
@dataclass
class SmolVLAFCConfig(SmolVLAConfig, FlowControlFields):
    def __post_init__(self):
        super().__post_init__()
        self.validate_flow_control()
