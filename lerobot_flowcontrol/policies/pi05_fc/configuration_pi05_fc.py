"""``pi05_fc``: LeRobot's pi0.5 with flow-control steering. Loads every ``pi05`` checkpoint."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.policies.pi05.configuration_pi05 import PI05Config

from ..common import FlowControlFields


@PreTrainedConfig.register_subclass("pi05_fc")
@dataclass
class PI05FCConfig(PI05Config, FlowControlFields):
    def __post_init__(self):
        super().__post_init__()
        self.validate_flow_control()
