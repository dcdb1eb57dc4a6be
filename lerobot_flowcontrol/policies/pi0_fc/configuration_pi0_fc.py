"""``pi0_fc``: LeRobot's pi0 with flow-control steering. Loads every ``pi0`` checkpoint."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.policies.pi0.configuration_pi0 import PI0Config

from lerobot_flowcontrol.core.errors import InvalidInputError

from ..backbone import BackboneConfig
from ..common import FlowControlFields


@PreTrainedConfig.register_subclass("pi0_fc")
@dataclass
class PI0FCConfig(PI0Config, FlowControlFields):
    """Attributes (besides :class:`~lerobot_flowcontrol.policies.common.FlowControlFields`):
    backbone: the Gemma / SigLIP sizes and vocabulary of a model smaller than PaliGemma
        (``--policy.backbone.*``; :mod:`lerobot_flowcontrol.policies.backbone`); None: the
        ``paligemma_variant`` / ``action_expert_variant`` LeRobot builds.
    """

    backbone: BackboneConfig | None = None

    def __post_init__(self):
        super().__post_init__()
        self.validate_flow_control()
        if self.backbone is not None:
            self.backbone.validate()
            if self.backbone.number_embedding != "learned":
                raise InvalidInputError(
                    "--policy.backbone.number_embedding is for pi05_fc, whose prompt holds the state as number "
                    "tokens; pi0's state enters through a projection: leave it at 'learned'"
                )
