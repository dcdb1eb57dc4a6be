"""Observation entries LeRobot's runners cannot carry from a robot: the simulator's object poses.

``lerobot-rollout`` builds a policy's observation from the robot's scalar and camera features only,
and a state-only policy of the simulation also reads ``observation.environment_state`` (object
poses). The plugin's simulated robots publish it with each observation; the teleop layer registers
that publication here as a source (policies never import teleop), and
:class:`EnvironmentStateProcessorStep` in the policy's preprocessor fills the key from it when the
runner did not. Where the runner gives the key (``lerobot-eval``, ``lerobot-record`` through the
keyboard teleop, the harness) the step does nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from lerobot.processor import ObservationProcessorStep, ProcessorStepRegistry
from lerobot.utils.constants import OBS_STATE

from lerobot_flowcontrol.core.errors import MissingInputError

OBS_ENV_STATE = "observation.environment_state"

_SOURCES: dict[str, Callable[[], Any]] = {}


def register_observation_source(key: str, source: Callable[[], Any]) -> None:
    """``source()`` returns the current value of observation entry ``key``, or None if it has none."""
    _SOURCES[key] = source


def observation_source(key: str) -> Callable[[], Any] | None:
    """The source registered for ``key`` (to chain a new one in front of it), or None."""
    return _SOURCES.get(key)


def observation_from_sources(key: str):
    source = _SOURCES.get(key)
    return None if source is None else source()


@ProcessorStepRegistry.register(name="flowcontrol_environment_state")
@dataclass
class EnvironmentStateProcessorStep(ObservationProcessorStep):
    """Adds ``observation.environment_state`` from the registered source when the observation lacks it."""

    key: str = OBS_ENV_STATE

    def observation(self, observation):
        if self.key in observation:
            return observation
        value = observation_from_sources(self.key)
        if value is None:
            raise MissingInputError(
                f"the policy needs {self.key} (the simulator's object poses), which only the plugin's "
                "simulated robots publish: use --robot.type=flowcontrol_panda_sim or flowcontrol_so101_sim"
            )
        state = observation.get(OBS_STATE)
        value = torch.as_tensor(np.asarray(value, dtype=np.float32))
        if torch.is_tensor(state):
            value = value.to(state.device).expand(*state.shape[:-1], value.shape[-1])
        out = dict(observation)
        out[self.key] = value
        return out

    def transform_features(self, features):
        return features

    def get_config(self) -> dict:
        return {"key": self.key}
