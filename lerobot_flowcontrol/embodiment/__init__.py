"""Robots described once: joints, gripper, units, action spaces, kinematics, control rate."""

from __future__ import annotations

from lerobot_flowcontrol.core.errors import EmbodimentMismatchError

from .embodiment import (
    ACTION_SPACES,
    EE_DELTA,
    JOINT_POSITION,
    JOINT_SPACES,
    JOINT_VELOCITY,
    ActionLayout,
    Embodiment,
    match_embodiment,
)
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
    observation_features,
    action_features=None,
    robot_type: str | None = None,
    robot_config: object = None,
    name: str | None = None,
) -> Embodiment:
    """The embodiment a robot fits: by its features and type (:func:`match_embodiment`), among all
    embodiments or only the one ``name``d, then checked against its config's units."""
    candidates = [get_embodiment(name)] if name is not None else list(EMBODIMENTS.values())
    emb = match_embodiment(candidates, observation_features, action_features, robot_type)
    if robot_config is not None:
        emb.check_robot_config(robot_type, robot_config)
    return emb


__all__ = [
    "ACTION_SPACES",
    "DEFAULT_EMBODIMENT",
    "EE_DELTA",
    "EMBODIMENTS",
    "JOINT_POSITION",
    "JOINT_SPACES",
    "JOINT_VELOCITY",
    "PANDA",
    "SO101",
    "ActionLayout",
    "Embodiment",
    "IKConfig",
    "Kinematics",
    "embodiment_for_robot",
    "get_embodiment",
    "match_embodiment",
]
