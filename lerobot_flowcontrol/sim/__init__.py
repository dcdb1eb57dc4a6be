"""The simulated Franka Panda world: MuJoCo scene, the paper's four tasks, env and experts.

Importing this registers the gymnasium ids ``gym_flowcontrol_panda/<task>`` (the ids LeRobot's
``--env.type=flowcontrol_panda --env.task=<task>`` resolves to) and the LeRobot env type.
"""

import gymnasium as gym

from .tasks import TASKS

GYM_NAMESPACE = "gym_flowcontrol_panda"

for _task in TASKS:
    _id = f"{GYM_NAMESPACE}/{_task}"
    if _id not in gym.registry:
        gym.register(id=_id, entry_point="lerobot_flowcontrol.sim.env:FlowControlPandaEnv", kwargs={"task": _task})

from .lerobot_env import FlowControlPandaEnvConfig  # noqa: E402

__all__ = ["FlowControlPandaEnvConfig", "GYM_NAMESPACE", "TASKS"]
