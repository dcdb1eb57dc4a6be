"""Keys -> Cartesian end-effector velocity -> IK -> the user action ``x_user`` in robot units.

``x_user`` has the policy's action layout (8-D DROID: 7 arm entries + gripper) and spans the
steered chunk steps. For joint-velocity policies (pi0.5-DROID) every step is the IK joint velocity;
for joint-position policies the steps are the joint targets the velocity reaches after
1, 2, ... control periods. The policy then normalises it with its own statistics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_flowcontrol.kinematics import PandaKinematics

from .keys import KeyState

ACTION_SPACES = ("joint_velocity", "joint_position")
ARM_DIMS = list(range(7))
GRIPPER_DIM = 7


@dataclass
class KeyboardSteeringConfig:
    """``speed``: end-effector speed of a held direction key (m/s). ``fps``: control rate."""

    speed: float = 0.10
    action_space: str = "joint_velocity"
    fps: float = 15.0

    def __post_init__(self):
        if self.action_space not in ACTION_SPACES:
            raise ValueError(f"action_space must be one of {ACTION_SPACES}, got {self.action_space!r}")
        if self.speed <= 0:
            raise ValueError(f"speed must be positive (m/s), got {self.speed}")


@dataclass
class SteeringInput:
    """A raw user action for the policy, and which action dims it steers."""

    action: np.ndarray  # (T, 8) robot units
    dims: list[int]
    cartesian: np.ndarray  # (3,) commanded end-effector velocity, m/s
    signature: object = None  # what re-planning compares (the held keys)


class KeyboardSteering:
    def __init__(self, config: KeyboardSteeringConfig | None = None, kinematics: PandaKinematics | None = None):
        self.config = config or KeyboardSteeringConfig()
        self.kin = kinematics or PandaKinematics()

    def cartesian_velocity(self, keys: KeyState) -> np.ndarray:
        return self.config.speed * keys.direction

    def user_action(self, q: np.ndarray, gripper: float, keys: KeyState, horizon: int) -> SteeringInput | None:
        """The user action for the current joint state ``q`` (7,), or None when no key is held."""
        if not keys.active:
            return None
        v = self.cartesian_velocity(keys)
        dims: list[int] = []
        qdot = np.zeros(7)
        if np.any(v):
            qdot = self.kin.joint_velocities(q, v)
            dims += ARM_DIMS
        g = keys.gripper
        if g is not None:
            dims.append(GRIPPER_DIM)
        g_val = float(gripper if g is None else g)
        if self.config.action_space == "joint_velocity":
            arm = np.repeat(qdot[None], horizon, axis=0)
        else:
            steps = np.arange(1, horizon + 1)[:, None] / self.config.fps
            arm = np.clip(np.asarray(q)[None] + steps * qdot[None], self.kin.q_low, self.kin.q_high)
        action = np.concatenate([arm, np.full((horizon, 1), g_val)], axis=1).astype(np.float32)
        return SteeringInput(action=action, dims=dims, cartesian=v, signature=keys.held)
