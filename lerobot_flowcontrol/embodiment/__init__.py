"""Robots described once: joints, gripper, units, action spaces, kinematics, control rate."""

from __future__ import annotations

from lerobot_flowcontrol.core.errors import EmbodimentMismatchError

from .embodiment import ACTION_SPACES, JOINT_POSITION, JOINT_VELOCITY, Embodiment, match_embodiment
from .kinematics import IKConfig, Kinematics
from .panda import PANDA
from .so_arm import SO101

EMBODIMENTS: dict[str, Embodiment] = {e.name: e for e in (PANDA, SO101)}
#: What checkpoints saved before embodiments existed (8-D DROID actions) were trained on.
DEFAULT_EMBODIMENT = PANDA.name


def get_embodiment(name: str) -> Embodiment:
    if name not in EMBODIMENTS:
        raise EmbodimentMismatchError(f"unknown embodiment {name!r}; choose one of {sorted(EMBODIMENTS)}")
    return EMBODIMENTS[name]


def embodiment_for_robot(
    observation_features, action_features=None, robot_type: str | None = None
) -> Embodiment:
    """The embodiment a robot's features fit (see :func:`match_embodiment`)."""
    return match_embodiment(list(EMBODIMENTS.values()), observation_features, action_features, robot_type)


__all__ = [
    "ACTION_SPACES",
    "DEFAULT_EMBODIMENT",
    "EMBODIMENTS",
    "JOINT_POSITION",
    "JOINT_VELOCITY",
    "PANDA",
    "SO101",
    "Embodiment",
    "IKConfig",
    "Kinematics",
    "embodiment_for_robot",
    "get_embodiment",
    "match_embodiment",
]
