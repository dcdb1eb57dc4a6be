"""``PI05FCPolicy``: LeRobot's PI05Policy plus flow-control steering (see ``steerable.py``)."""

from __future__ import annotations

from lerobot.policies.pi05 import modeling_pi05
from lerobot.policies.pi05.modeling_pi05 import PI05Policy

from ..backbone import backbone_sizes
from ..steerable import FlowSteeringMixin
from .configuration_pi05_fc import PI05FCConfig


class PI05FCPolicy(FlowSteeringMixin, PI05Policy):
    config_class = PI05FCConfig
    name = "pi05_fc"
    flow_module_attr = "model"

    def __init__(self, config: PI05FCConfig, **kwargs):
        with backbone_sizes(modeling_pi05, config.backbone):
            super().__init__(config, **kwargs)
