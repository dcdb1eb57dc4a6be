"""``SmolVLAFCPolicy``: LeRobot's SmolVLAPolicy plus flow-control steering (see ``steerable.py``)."""

from __future__ import annotations

import torch
from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy
from lerobot.policies.utils import populate_queues
from lerobot.utils.constants import ACTION
from torch import Tensor

from lerobot_flowcontrol.core.errors import SteeringUnavailableError

from ..steerable import FlowSteeringMixin
from .configuration_smolvla_fc import SmolVLAFCConfig


class _SmolVLAChunksThroughPredict(SmolVLAPolicy):
    """SmolVLA whose ``select_action`` samples a fresh chunk through ``predict_action_chunk``.

    LeRobot's ``SmolVLAPolicy.select_action`` calls its private ``_get_action_chunk`` directly, so a
    chunk it queues would bypass the steering that ``predict_action_chunk`` applies. Otherwise the
    same steps in the same order (the observation joins the queues once, the same RNG draws): with
    no steering input the actions are bit-identical to the parent's.
    """

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None, **kwargs) -> Tensor:
        if self._rtc_enabled():
            raise SteeringUnavailableError(
                "RTC is not supported for select_action, use it with predict_action_chunk (as SmolVLA)"
            )
        self.eval()
        if len(self._queues[ACTION]) == 0:
            # predict_action_chunk prepares the batch and fills the observation queues itself.
            actions = self.predict_action_chunk(batch, noise=noise)
            self._queues[ACTION].extend(actions.transpose(0, 1)[: self.config.n_action_steps])
        else:
            batch = self._prepare_batch(batch)
            self._queues = populate_queues(self._queues, batch, exclude_keys=[ACTION])
        return self._queues[ACTION].popleft()


class SmolVLAFCPolicy(FlowSteeringMixin, _SmolVLAChunksThroughPredict):
    config_class = SmolVLAFCConfig
    name = "smolvla_fc"
    flow_module_attr = "model"

    @property
    def num_flow_steps(self) -> int:
        return int(self.config.num_steps)
