"""The simulated DROID-like Panda as a LeRobot ``Robot`` (``--robot.type=flowcontrol_panda_sim``).

Observation: ``joint1.pos`` .. ``joint7.pos``, ``gripper.pos`` (0 open .. 1 closed) and the
``scene`` / ``wrist`` camera frames; action (``--robot.action_mode``): ``joint1.vel`` ..
``joint7.vel``, ``gripper.pos`` (the 8-D DROID action, the default), ``joint1.pos`` .. for
``joint_position``, or ``delta_x`` .. ``delta_wz``, ``gripper.pos`` for ``ee_delta`` (LIBERO's
end-effector deltas, applied through the env's IK). Every observation is also published on the observation bus with the
sim's facts (success test, trial number, object state) for the flow-control teleop.
"""

from __future__ import annotations

from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

from .config_flowcontrol_panda_sim import FlowControlPandaSimConfig
from .sim_robot import SimulatedRobot


class FlowControlPandaSim(SimulatedRobot):
    config_class = FlowControlPandaSimConfig
    name = "flowcontrol_panda_sim"
    embodiment = FlowControlPandaEnv.embodiment

    @property
    def action_features(self) -> dict:
        return dict.fromkeys(self.embodiment.action_names(self.config.action_mode), float)

    def make_env(self) -> FlowControlPandaEnv:
        return FlowControlPandaEnv(
            self.config.task,
            image_size=self.config.image_size,
            cameras=tuple(self.config.camera_names),
            action_mode=self.config.action_mode,
            gap_cm=self.config.gap_cm,
            target=self.config.target,
        )
