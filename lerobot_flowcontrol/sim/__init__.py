"""The simulated Franka Panda world: MuJoCo scene, the paper's four tasks, env, experts, operators.

Nothing is registered on import: the plugin entry module calls :func:`register_gym_envs` (the
gymnasium ids ``gym_flowcontrol_panda/<task>`` that LeRobot's ``--env.type=flowcontrol_panda
--env.task=<task>`` resolves to) and :func:`lerobot_flowcontrol.sim.operators.register`.
"""

from .tasks import TASKS

GYM_NAMESPACE = "gym_flowcontrol_panda"


def register_gym_envs() -> None:
    import gymnasium as gym

    for task in TASKS:
        gym_id = f"{GYM_NAMESPACE}/{task}"
        if gym_id not in gym.registry:
            gym.register(
                id=gym_id,
                entry_point="lerobot_flowcontrol.sim.env:FlowControlPandaEnv",
                kwargs={"task": task},
            )


__all__ = ["GYM_NAMESPACE", "TASKS", "register_gym_envs"]
