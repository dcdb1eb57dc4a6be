"""MuJoCo, imported with a headless GL backend unless a display exists.

MuJoCo picks its GL backend once, when it is first imported (``MUJOCO_GL``), so the choice has to
be made before that import: the sim's modules import ``mujoco`` from here. An explicit
``MUJOCO_GL`` always wins.
"""

import os

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

__all__ = ["mujoco"]
