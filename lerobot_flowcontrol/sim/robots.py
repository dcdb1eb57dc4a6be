"""The simulated robots, by name: each one's env, scripted expert and expert episode runner.

``panda`` (the DROID-like Franka, the paper's four tasks) and ``so101`` (the SO-101 arm,
two_block). Code that works with either (demos, rollouts, experiments) asks here.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

from lerobot_flowcontrol.core.errors import InvalidInputError


@dataclass(frozen=True)
class SimRobot:
    name: str
    env_class: type
    expert_class: type
    expert_config_class: type
    run_expert_episode: Callable
    tasks: tuple[str, ...]
    dataset_robot_type: str  # the ``robot_type`` written into datasets made from its demos
    # two_block's keyboard protocol: hold "left" until the gripper is this close (m, sideways) to the
    # left block; the Panda's 5 cm scaled to the arm.
    key_release_margin: float
    # The simulated operators' distances and speeds (heights, radii, the slowest judged motion) are
    # the Panda's times this: the arm's size.
    operator_scale: float = 1.0
    handover_s: float = 1.0  # expert hand-overs: the expert drives this long, then the policy

    def make_env(self, task: str = "two_block", **kwargs):
        return self.env_class(task, **kwargs)


@functools.cache  # asked once per control step by the keyboard protocol
def sim_robot(name: str) -> SimRobot:
    """``panda`` or ``so101``."""
    if name == "panda":
        from .env import FlowControlPandaEnv
        from .experts import ExpertConfig, ScriptedExpert, run_expert_episode
        from .tasks import TASKS

        return SimRobot(
            "panda",
            FlowControlPandaEnv,
            ScriptedExpert,
            ExpertConfig,
            run_expert_episode,
            TASKS,
            "franka_panda_sim",
            key_release_margin=0.05,
        )
    if name == "so101":
        from .so101_env import FlowControlSO101Env
        from .so101_expert import SO101Expert, SO101ExpertConfig, run_so101_expert_episode
        from .tasks import SO101_TASKS

        return SimRobot(
            "so101",
            FlowControlSO101Env,
            SO101Expert,
            SO101ExpertConfig,
            run_so101_expert_episode,
            SO101_TASKS,
            "so101_sim",
            key_release_margin=0.02,
            operator_scale=0.5,
        )
    raise InvalidInputError(f"unknown simulated robot {name!r}; choose panda or so101")


def sim_robot_of(env) -> SimRobot:
    """The simulated robot an env instance belongs to (its ``robot`` attribute)."""
    name = getattr(env, "robot", None)
    if name is None:
        raise InvalidInputError(
            f"{type(env).__name__} is not one of the plugin's simulated envs (it has no `robot`): "
            "pass the env itself, not a wrapper (env.unwrapped)"
        )
    return sim_robot(name)


SIM_ROBOTS = ("panda", "so101")
