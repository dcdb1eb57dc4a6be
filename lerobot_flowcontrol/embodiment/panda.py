"""The Franka Panda as in DROID: 7 joints in radians, a gripper in [0, 1], 15 Hz; joint-velocity
(DROID), joint-position and end-effector-delta (LIBERO) actions."""

from __future__ import annotations

import numpy as np

from .embodiment import EE_DELTA, JOINT_SPACES, Embodiment
from .urdf import URDFDescription

PANDA_URDF = URDFDescription("panda_description", "urdf/panda.urdf")

PANDA = Embodiment(
    name="panda",
    joints=tuple(f"joint{i}" for i in range(1, 8)),
    urdf_joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
    urdf=PANDA_URDF,
    ee_frame="panda_hand_tcp",
    # DROID's reset pose.
    home=(0.0, -np.pi / 5, 0.0, -4 * np.pi / 5, 0.0, 3 * np.pi / 5, 0.0),
    # DROID's control rate, which pi0.5-DROID and the shipped policies were trained at.
    control_hz=15,
    action_spaces=(*JOINT_SPACES, EE_DELTA),
    robot_types=("flowcontrol_panda_sim",),
)
