"""``pi0_fc``: LeRobot's pi0 with flow-control steering. Loads every ``pi0`` checkpoint."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.policies.pi0.configuration_pi0 import PI0Config

from ..common import FlowControlFields


@PreTrainedConfig.register_subclass("pi0_fc")
@dataclass
class PI0FCConfig(PI0Config, FlowControlFields):
    def __post_init__(self):
        super().__post_init__()
        self.validate_flow_control()
