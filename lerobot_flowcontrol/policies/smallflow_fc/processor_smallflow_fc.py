"""Processors of ``smallflow_fc``: LeRobot's default policy steps (normalise in, unnormalise out),
plus the object poses from the simulated robot where a runner does not pass them
(``lerobot-rollout``; :mod:`lerobot_flowcontrol.policies.observation_sources`) and, with
``tcp_features``, the TCP position computed from the joints before normalisation (and, with
``relative_positions``, objects' positions relative to it; with ``nearest_first``, the same nearest
the TCP first) and, with ``object_offsets``, one object's position relative to another's."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    ObservationProcessorStep,
    ProcessorStepRegistry,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)

from lerobot_flowcontrol.core.errors import MissingInputError
from lerobot_flowcontrol.embodiment import DEFAULT_EMBODIMENT, get_embodiment

from ..common import nearest_dim, object_offsets_dim, relative_dim
from ..observation_sources import OBS_ENV_STATE, EnvironmentStateProcessorStep
from .configuration_smallflow_fc import OBS_NEAREST, OBS_OFFSETS, OBS_RELATIVE, OBS_TCP, SmallFlowFCConfig

# Metres -> about unit scale over a table workspace, so 1 cm is 0.1 of an input unit.
TCP_SCALE = 0.1
# Object offsets carry the last centimetres of a place (TCP-relative positions carry the coarse
# aim): 2 cm per unit puts cup_stack's 1.5 cm nesting tolerance at 0.75 of an input unit, and the
# clip at 10 cm keeps a far object from being a large input.
OFFSET_SCALE = 0.02
OFFSET_CLIP = 5.0


def _env_state(observation, option: str) -> torch.Tensor:
    if OBS_ENV_STATE not in observation:
        raise MissingInputError(
            f"{option} need {OBS_ENV_STATE!r} in the observation, which has {sorted(observation)}"
        )
    return torch.as_tensor(observation[OBS_ENV_STATE]).float()


@ProcessorStepRegistry.register(name="flowcontrol_tcp_position")
@dataclass
class TCPPositionProcessorStep(ObservationProcessorStep):
    """Adds ``observation.tcp_pos``: the end effector's position (forward kinematics of the
    ``embodiment``, Pinocchio) of the raw joint state, any leading shape (history frames too), centred on the embodiment's
    ``workspace_center`` and divided by ``scale`` (metres per unit, default ``TCP_SCALE``). Runs before the normaliser, which leaves this key alone (not in its stats).

    Why: the policy acts in joint velocities but must grasp and place to within a centimetre of
    objects given in Cartesian coordinates; learned implicitly, forward kinematics is the
    imprecise part of a 1 M-parameter policy (grasps 3 cm off after a steer).

    With ``relative_positions`` (``[start, length]`` slices of ``observation.environment_state``, length 3 for xyz or 2
    for xy) it also adds ``observation.relative_pos``: each slice minus the TCP's position, divided
    by ``scale``, concatenated in order. With ``nearest_first`` = N it also adds
    ``observation.nearest_pos``: the first N of those relative positions again, sorted by their xy
    distance to the TCP (nearest first), frame by frame, so that training's history stacks and
    inference's single frames sort alike."""

    state_key: str = "observation.state"
    embodiment: str = DEFAULT_EMBODIMENT
    scale: float = TCP_SCALE  # metres per unit
    relative_positions: list[list[int]] = field(default_factory=list)
    nearest_first: int = 0
    _emb: object = field(default=None, init=False, repr=False)
    _kin: object = field(default=None, init=False, repr=False)

    def observation(self, observation):
        q = torch.as_tensor(observation[self.state_key])
        if self._kin is None:  # once: this runs every control step
            self._emb = get_embodiment(self.embodiment)
            self._kin = self._emb.kinematics()
        emb = self._emb
        flat = emb.joints_to_rad(
            q.detach().reshape(-1, q.shape[-1])[:, : emb.n_joints].double().cpu().numpy()
        )
        world = torch.from_numpy(np.stack([self._kin.fk(row)[0] for row in flat])).float()
        world = world.reshape(*q.shape[:-1], 3).to(q.device)
        out = dict(observation)
        out[OBS_TCP] = (world - torch.tensor(emb.workspace_center, device=q.device)) / self.scale
        if self.relative_positions:
            env = _env_state(observation, "relative_positions")
            rel = [(env[..., a : a + n] - world[..., :n]) / self.scale for a, n in self.relative_positions]
            out[OBS_RELATIVE] = torch.cat(rel, dim=-1)
            if self.nearest_first:
                objs = torch.stack(rel[: self.nearest_first], dim=-2)  # (..., N, length)
                order = objs[..., :2].norm(dim=-1).argsort(dim=-1, stable=True)
                order = order[..., None].expand_as(objs)
                out[OBS_NEAREST] = objs.gather(-2, order).flatten(-2)
        return out

    def transform_features(self, features):
        obs = features[PipelineFeatureType.OBSERVATION]
        obs[OBS_TCP] = PolicyFeature(type=FeatureType.STATE, shape=(3,))
        if self.relative_positions:
            obs[OBS_RELATIVE] = PolicyFeature(
                type=FeatureType.STATE, shape=(relative_dim(self.relative_positions),)
            )
        if self.nearest_first:
            obs[OBS_NEAREST] = PolicyFeature(
                type=FeatureType.STATE, shape=(nearest_dim(self.nearest_first, self.relative_positions),)
            )
        return features

    def get_config(self) -> dict:
        cfg = {"state_key": self.state_key, "embodiment": self.embodiment, "scale": self.scale}
        if self.relative_positions:  # absent otherwise, so earlier checkpoints' processors read the same
            cfg["relative_positions"] = self.relative_positions
        if self.nearest_first:
            cfg["nearest_first"] = self.nearest_first
        return cfg


@ProcessorStepRegistry.register(name="flowcontrol_object_offsets")
@dataclass
class ObjectOffsetsProcessorStep(ObservationProcessorStep):
    """Adds ``observation.object_offsets``: for each ``[start, from, length]`` of ``object_offsets``, the
    position at ``start`` of ``observation.environment_state`` minus the one at ``from``, divided
    by ``scale`` (metres per unit) and clipped to +-``clip``, concatenated in order; any leading
    shape (history frames too). Runs before the normaliser, which leaves this key alone."""

    object_offsets: list[list[int]] = field(default_factory=list)
    scale: float = OFFSET_SCALE
    clip: float = OFFSET_CLIP

    def observation(self, observation):
        if not self.object_offsets:
            return observation
        env = _env_state(observation, "object_offsets")
        parts = [(env[..., a : a + n] - env[..., b : b + n]) / self.scale for a, b, n in self.object_offsets]
        out = dict(observation)
        out[OBS_OFFSETS] = torch.cat(parts, dim=-1).clamp(-self.clip, self.clip)
        return out

    def transform_features(self, features):
        features[PipelineFeatureType.OBSERVATION][OBS_OFFSETS] = PolicyFeature(
            type=FeatureType.STATE, shape=(object_offsets_dim(self.object_offsets),)
        )
        return features

    def get_config(self) -> dict:
        return {"object_offsets": self.object_offsets, "scale": self.scale, "clip": self.clip}


def make_smallflow_fc_pre_post_processors(config: SmallFlowFCConfig, dataset_stats=None):
    steps = make_default_policy_processor_steps(config, dataset_stats)
    tcp = (
        [
            TCPPositionProcessorStep(
                embodiment=config.embodiment,
                relative_positions=config.relative_positions,
                nearest_first=config.nearest_first,
            )
        ]
        if config.tcp_features
        else []
    )
    env = [EnvironmentStateProcessorStep()] if OBS_ENV_STATE in config.input_features else []
    offsets = (
        [ObjectOffsetsProcessorStep(object_offsets=config.object_offsets)] if config.object_offsets else []
    )
    return make_policy_processor_pipelines(
        input_steps=[
            steps.rename_observations,
            steps.add_batch_dim,
            *env,
            *tcp,
            *offsets,
            steps.normalize,
            steps.to_device,
        ],
        output_steps=[steps.unnormalize, steps.to_cpu],
    )
