"""lerobot-flowcontrol: steer frozen pi0-family policies through their flow's initial condition.

Importing the package registers its LeRobot types (policies ``pi05_fc`` and ``pi0_fc``, env
``flowcontrol_panda``) and the gymnasium ids ``gym_flowcontrol_panda/<task>``.
"""

import os as _os

# Headless by default: MuJoCo picks its GL backend when first imported.
if not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

from . import policies, robots, sim, teleoperators  # noqa: E402,F401  (registration side effect)
from .tiny import maybe_apply_tiny_from_env as _maybe_tiny  # noqa: E402

_maybe_tiny()
