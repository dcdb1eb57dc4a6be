"""The simulated worlds: the DROID-like Franka Panda with the paper's four tasks, and the SO-101 arm
with two_block: MuJoCo scenes, tasks, envs, scripted experts, simulated operators.

Nothing is registered on import: the plugin entry module calls :func:`register_gym_envs` (the
gymnasium ids ``gym_flowcontrol_panda/<task>`` and ``gym_flowcontrol_so101/<task>`` that LeRobot's
``--env.type=flowcontrol_panda`` / ``flowcontrol_so101`` with ``--env.task=<task>`` resolve to) and :func:`lerobot_flowcontrol.sim.operators.register`.
"""

from .tasks import TASKS

GYM_NAMESPACE = "gym_flowcontrol_panda"
SO101_GYM_NAMESPACE = "gym_flowcontrol_so101"
# The SO-101 arm's task_names, here so that registering its gym ids loads no arm module.
SO101_TASKS = ("two_block",)


def register_gym_envs() -> None:
    import gymnasium as gym

    for namespace, tasks, entry in (
        (GYM_NAMESPACE, TASKS, "lerobot_flowcontrol.sim.robots.panda:FlowControlPandaEnv"),
        (SO101_GYM_NAMESPACE, SO101_TASKS, "lerobot_flowcontrol.sim.robots.so101:FlowControlSO101Env"),
    ):
        for task in tasks:
            gym_id = f"{namespace}/{task}"
            if gym_id not in gym.registry:
                gym.register(id=gym_id, entry_point=entry, kwargs={"task": task})


__all__ = ["GYM_NAMESPACE", "SO101_GYM_NAMESPACE", "SO101_TASKS", "TASKS", "register_gym_envs"]
