"""``PI0FCPolicy``: LeRobot's PI0Policy plus flow-control steering (see ``steerable.py``)."""

from __future__ import annotations

from lerobot.policies.pi0 import modeling_pi0
from lerobot.policies.pi0.modeling_pi0 import PI0Policy

from ..backbone import backbone_sizes
from ..steerable import FlowSteeringMixin
from .configuration_pi0_fc import PI0FCConfig


class PI0FCPolicy(FlowSteeringMixin, PI0Policy):
    config_class = PI0FCConfig
    name = "pi0_fc"
    flow_module_attr = "model"

    def __init__(self, config: PI0FCConfig, **kwargs):
        with backbone_sizes(modeling_pi0, config.backbone):
            super().__init__(config, **kwargs)
