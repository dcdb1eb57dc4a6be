"""The simulated SO-101 as a LeRobot ``Robot`` (``--robot.type=flowcontrol_so101_sim``): a stand-in
for ``so101_follower`` with the real class's joint features and units, driving the MuJoCo arm.

Observation: ``shoulder_pan.pos`` .. ``wrist_roll.pos`` (degrees), ``gripper.pos`` (0-100) and the
``front`` / ``wrist`` camera frames; action: the same joint names, absolute targets. Published on
the observation bus like the simulated Panda's.
"""

from __future__ import annotations

import functools

import numpy as np

from lerobot_flowcontrol.core.errors import EmbodimentMismatchError
from lerobot_flowcontrol.sim.robots.so101 import FlowControlSO101Env

from .config_flowcontrol_so101_sim import FlowControlSO101SimConfig
from .sim_robot import SimulatedRobot


@functools.cache
def so101_follower_features() -> tuple[str, ...]:
    """The joint features of LeRobot's ``so101_follower``, from the real class (never connected)."""
    from lerobot.robots.so_follower import SO101Follower, SO101FollowerConfig

    robot = SO101Follower(SO101FollowerConfig(port="unused-never-connected", id="flowcontrol_so101_sim"))
    return tuple(k for k, v in robot.observation_features.items() if v is float)


class FlowControlSO101Sim(SimulatedRobot):
    config_class = FlowControlSO101SimConfig
    name = "flowcontrol_so101_sim"
    embodiment = FlowControlSO101Env.embodiment

    def __init__(self, config: FlowControlSO101SimConfig):
        super().__init__(config)
        real = list(so101_follower_features())
        if real != self.embodiment.state_names:
            raise EmbodimentMismatchError(
                f"LeRobot's so101_follower has the joints {real}; the so101 embodiment expects "
                f"{self.embodiment.state_names}: this LeRobot version is not supported"
            )

    @property
    def state_names(self) -> list[str]:
        return list(so101_follower_features())

    @property
    def action_features(self) -> dict:
        return dict.fromkeys(so101_follower_features(), float)

    def make_env(self) -> FlowControlSO101Env:
        return FlowControlSO101Env(
            self.config.task,
            image_size=self.config.image_size,
            cameras=tuple(self.config.camera_names),
            target=self.config.target,
        )

    def env_action(self, action: dict) -> tuple[np.ndarray, dict]:
        # As SOFollower.send_action: motor names without ".pos", the goal clipped near the present
        # position, and the goal actually sent returned.
        goal = {n.removesuffix(".pos"): float(action[n]) for n in self.action_features}
        cap = self.config.max_relative_target
        if cap is not None:
            from lerobot.robots.utils import ensure_safe_goal_position

            present = dict(zip(goal, self._obs["agent_pos"].astype(float), strict=True))
            goal = ensure_safe_goal_position({m: (goal[m], present[m]) for m in goal}, cap)
        return np.array(list(goal.values())), {f"{m}.pos": v for m, v in goal.items()}
