"""The simulated Panda's MuJoCo side: finger joints and servo gains on top of the embodiment's URDF.

One URDF (the embodiment's, from example-robot-data's ``panda_description``) serves MuJoCo and
Pinocchio, so their kinematics agree by construction. MuJoCo gets position servos (Menagerie
gains), armature and gravity compensation on top of the URDF, because the URDF has no actuators
and its tiny link inertias make plain servos unstable.
"""

from __future__ import annotations

import numpy as np

from lerobot_flowcontrol.embodiment import PANDA

EMBODIMENT = PANDA
ARM_JOINTS = PANDA.urdf_joints
HOME_Q = np.asarray(PANDA.home, dtype=float)
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
FINGER_OPEN = 0.04  # metres per finger
KP = np.array([4500, 4500, 3500, 3500, 2000, 2000, 2000], dtype=float)


def urdf_text() -> str:
    return PANDA.urdf.text()
