"""How the person's steering travels to a remote policy: named components of ``observation.state``.

LeRobot's remote inference checks the observation a robot sends against the features the server
declares, exactly (names, order, shapes), and ``lerobot-rollout`` builds that observation from the
robot's features alone: every scalar a robot declares lands in ``observation.state``. So the user
action rides there, under names both ends derive from the same two facts (the policy's action
names and its steering horizon ``tau``), after the robot's joints and, for the simulation's
state-only policies, its object poses:

- ``steer.active``: 1 while a key that steers is held (the policy's input is None otherwise);
- ``steer.epoch``: the count of key changes so far; the server copies it onto every action of the
  chunk it samples (the extra action component ``steer.epoch``), and the robot executes only
  actions of the current epoch;
- ``steer.level``: the escalation level of the keys (``steering.escalation``), in [0, 1];
- ``steer.dim.<action>``: 1 for each action dimension the input steers;
- ``steer.u<t>.<action>``: the user action, robot units, step ``t`` of ``tau``.

The robot side (:class:`~lerobot_flowcontrol.robots.flowcontrol_tap.FlowControlTap`) encodes, the
server (:mod:`lerobot_flowcontrol.remote_inference`) decodes; neither imports the other.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lerobot_flowcontrol.core.errors import InvalidInputError

from .user_action import SteeringInput

ACTIVE = "steer.active"
EPOCH = "steer.epoch"
LEVEL = "steer.level"
_HEAD = 3  # active, epoch, level


def steer_names(action_names: Sequence[str], horizon: int) -> list[str]:
    """The steering components of ``observation.state``, in order."""
    if horizon < 1:
        raise InvalidInputError(
            f"the steering horizon (the policy's steering.tau) must be >= 1; got {horizon}"
        )
    return [
        ACTIVE,
        EPOCH,
        LEVEL,
        *(f"steer.dim.{a}" for a in action_names),
        *(f"steer.u{t}.{a}" for t in range(horizon) for a in action_names),
    ]


def rider_names(feature: str, width: int) -> list[str]:
    """The components under which a tensor feature other than the state rides in it
    (``observation.environment_state`` -> ``environment_state.0`` ...)."""
    short = feature.removeprefix("observation.")
    return [f"{short}.{i}" for i in range(width)]


def encode(inp: SteeringInput | None, epoch: int, action_dim: int, horizon: int) -> list[float]:
    """The steering components' values for one observation, in :func:`steer_names` order: ``inp``
    (None: no key that steers) of ``epoch``."""
    a = action_dim
    u = np.zeros((horizon, a), dtype=np.float32)
    mask = np.zeros(a, dtype=np.float32)
    if inp is not None:
        action = np.asarray(inp.action, dtype=np.float32).reshape(-1, a)
        if action.shape[0] != horizon:
            raise InvalidInputError(
                f"the user action spans {action.shape[0]} steps but the steering horizon is {horizon}"
            )
        u[:] = action
        mask[list(inp.dims)] = 1.0
    level = 0.0 if inp is None else float(inp.level)
    return [1.0 if inp is not None else 0.0, float(epoch), level, *mask.tolist(), *u.reshape(-1).tolist()]


@dataclass(frozen=True)
class RemoteSteering:
    """The steering of one observation, decoded: ``action`` (T, A) robot units and the steered
    ``dims`` when ``active``, the escalation ``level``, and the ``epoch`` its actions belong to."""

    active: bool
    epoch: float
    dims: list[int]
    action: np.ndarray
    level: float = 0.0


def decode(values: np.ndarray, action_dim: int, horizon: int) -> RemoteSteering:
    """Inverse of :func:`encode` on the components' values, in :func:`steer_names` order."""
    values = np.asarray(values, dtype=np.float32)
    if values.shape != (_HEAD + action_dim * (1 + horizon),):
        raise InvalidInputError(
            f"{values.size} steering components; {_HEAD + action_dim * (1 + horizon)} expected "
            f"(action dim {action_dim}, horizon {horizon}): give the robot's --robot.steer_horizon the "
            "served policy's steering.tau, and run the same plugin version at both ends"
        )
    mask = values[_HEAD : _HEAD + action_dim]
    return RemoteSteering(
        active=bool(values[0] > 0.5),
        epoch=float(values[1]),
        dims=[int(i) for i in np.flatnonzero(mask > 0.5)],
        action=values[_HEAD + action_dim :].reshape(horizon, action_dim).copy(),
        level=float(values[2]),
    )
