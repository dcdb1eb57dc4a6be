"""The Franka Panda, from example-robot-data's ``panda_description``, for MuJoCo and Pinocchio.

One URDF serves both simulators, so their kinematics agree by construction. MuJoCo gets position
servos (Menagerie gains), armature and gravity compensation on top of the URDF, because the URDF
has no actuators and its tiny link inertias make plain servos unstable.
"""

from __future__ import annotations

import functools
import site
import sys
from pathlib import Path

import numpy as np

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
TCP_FRAME = "panda_hand_tcp"
#: DROID's reset pose.
HOME_Q = np.array([0.0, -np.pi / 5, 0.0, -4 * np.pi / 5, 0.0, 3 * np.pi / 5, 0.0])
FINGER_OPEN = 0.04  # metres per finger
KP = np.array([4500, 4500, 3500, 3500, 2000, 2000, 2000], dtype=float)


@functools.cache
def panda_description_dir() -> Path:
    """Locate ``panda_description`` inside the cmeel prefix of example-robot-data (no Python module)."""
    candidates = [Path(p) for p in site.getsitepackages() + [site.getusersitepackages()]]
    candidates += [Path(p) for p in sys.path if p]
    for base in candidates:
        d = base / "cmeel.prefix" / "share" / "example-robot-data" / "robots" / "panda_description"
        if (d / "urdf" / "panda.urdf").is_file():
            return d
    raise FileNotFoundError(
        "example-robot-data's panda_description was not found; install it with "
        "`pip install example-robot-data` (it ships under <site-packages>/cmeel.prefix/share)"
    )


@functools.cache
def panda_urdf_text() -> str:
    d = panda_description_dir()
    text = (d / "urdf" / "panda.urdf").read_text()
    return text.replace("package://example-robot-data/robots/panda_description", str(d))


def joint_limits() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower, upper position limits and velocity limits of the 7 arm joints (from the URDF)."""
    model = pinocchio_model()
    ids = [model.getJointId(j) for j in ARM_JOINTS]
    idx_q = [model.joints[i].idx_q for i in ids]
    idx_v = [model.joints[i].idx_v for i in ids]
    return (np.asarray(model.lowerPositionLimit)[idx_q].copy(), np.asarray(model.upperPositionLimit)[idx_q].copy(),
            np.asarray(model.velocityLimit)[idx_v].copy())


@functools.cache
def pinocchio_model():
    import pinocchio as pin

    return pin.buildModelFromXML(panda_urdf_text())
