"""``PI05FCPolicy``: LeRobot's PI05Policy plus flow-control steering (see ``steerable.py``)."""

from __future__ import annotations

from lerobot.policies.pi05 import modeling_pi05
from lerobot.policies.pi05.modeling_pi05 import PI05Policy

from ..backbone import STATE_BINS, backbone_sizes, fix_number_embeddings
from ..steerable import FlowSteeringMixin
from ..tokenizers import number_token_ids
from .configuration_pi05_fc import PI05FCConfig


class PI05FCPolicy(FlowSteeringMixin, PI05Policy):
    config_class = PI05FCConfig
    name = "pi05_fc"
    flow_module_attr = "model"

    def __init__(self, config: PI05FCConfig, **kwargs):
        with backbone_sizes(modeling_pi05, config.backbone):
            super().__init__(config, **kwargs)
        if config.backbone is not None and config.backbone.number_embedding == "fourier":
            fix_number_embeddings(
                self.model.paligemma_with_expert.paligemma.model.language_model.get_input_embeddings(),
                number_token_ids(config.tokenizer_name, STATE_BINS),
            )
