"""The simulated robots, by name: each one an arm of the same tabletop world.

``panda`` (the DROID-like Franka, the paper's four tasks) and ``so101`` (the SO-101 arm,
two_block). Code that works with either (demos, rollouts, experiments) asks here; an arm's module
(:mod:`.panda`, :mod:`.so101`) holds all that is its own (:class:`~.base.SimRobot` is the seam).
"""

from __future__ import annotations

import functools

from lerobot_flowcontrol.core.errors import InvalidInputError

from .base import SimRobot

SIM_ROBOTS = ("panda", "so101")


@functools.cache  # asked once per control step by the keyboard protocol
def sim_robot(name: str) -> SimRobot:
    """``panda`` or ``so101``: the arm (its env, expert, tasks and settings)."""
    if name == "panda":
        from .panda import PANDA

        return PANDA
    if name == "so101":
        from .so101 import SO101_ARM

        return SO101_ARM
    raise InvalidInputError(f"unknown simulated robot {name!r}; choose one of {', '.join(SIM_ROBOTS)}")


def sim_robot_of(env) -> SimRobot:
    """The simulated robot an env instance belongs to (its ``arm``)."""
    arm = getattr(env, "arm", None)
    if not isinstance(arm, SimRobot):
        raise InvalidInputError(
            f"{type(env).__name__} is not one of the plugin's simulated envs (it has no `arm`): "
            "pass the env itself, not a wrapper (env.unwrapped)"
        )
    return arm


def make_task(name: str, gap_cm: int = 4, robot: str = "panda", target: str = "any"):
    """The task ``name`` as laid out for ``robot`` (``panda`` or ``so101``), succeeding on ``target``."""
    return sim_robot(robot).make_task(name, gap_cm=gap_cm, target=target)


def task_for_target(
    name: str, gap_cm: int = 4, robot: str = "panda", target: str = "any", flag: str = "--env.target"
):
    """:func:`make_task`, with ``target`` checked first; errors name ``flag``, the option the user set
    (``--env.target`` for ``lerobot-eval``, ``--robot.target`` for a simulated robot)."""
    from ..tasks import TARGETS

    if target not in TARGETS:
        raise InvalidInputError(f"{flag} must be one of {', '.join(TARGETS)}; got {target!r}")
    try:
        return make_task(name, gap_cm, robot=robot, target=target)
    except InvalidInputError as e:
        raise InvalidInputError(f"{flag}={target}: {e}") from None


__all__ = ["SIM_ROBOTS", "SimRobot", "make_task", "sim_robot", "sim_robot_of", "task_for_target"]
