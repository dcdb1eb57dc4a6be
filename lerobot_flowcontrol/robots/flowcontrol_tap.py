"""A transparent wrapper robot that publishes observations for the flow-control teleop.

At connect it checks that the inner robot carries an embodiment's joints and actions (by
feature name), so a robot that flow control cannot steer is refused before anything moves.
"""

from __future__ import annotations

from lerobot.robots.robot import Robot
from lerobot.robots.utils import make_robot_from_config

from lerobot_flowcontrol.core.errors import EmbodimentMismatchError
from lerobot_flowcontrol.embodiment import embodiment_for_robot, get_embodiment
from lerobot_flowcontrol.teleop.bus import BUS

from .config_flowcontrol_tap import FlowControlTapConfig


class FlowControlTap(Robot):
    config_class = FlowControlTapConfig
    name = "flowcontrol_tap"

    def __init__(self, config: FlowControlTapConfig):  # noqa: D107
        super().__init__(config)
        self.config = config
        self.inner = make_robot_from_config(config.inner_config())
        self.robot_type = self.inner.name
        self.cameras = getattr(self.inner, "cameras", {})
        self.embodiment = None

    @property
    def observation_features(self) -> dict:
        return self.inner.observation_features

    @property
    def action_features(self) -> dict:
        return self.inner.action_features

    @property
    def is_connected(self) -> bool:
        return self.inner.is_connected

    def connect(self, calibrate: bool = True) -> None:
        self.embodiment = self._check_embodiment()
        self.inner.connect(calibrate)

    def _check_embodiment(self):
        """The embodiment the inner robot fits; refuses (before connecting it) a robot that fits none."""
        obs, act = self.inner.observation_features, self.inner.action_features
        inner_cfg = getattr(self.inner, "config", None)
        robot_type = self.config.inner_type
        if self.config.embodiment is None:
            emb = embodiment_for_robot(obs, act, robot_type)
        else:
            emb = get_embodiment(self.config.embodiment)
            missing = emb.missing_features(obs, act)
            if missing:
                raise EmbodimentMismatchError(
                    f"--robot.embodiment={emb.name}, but the {self.inner.name} robot lacks {missing}; "
                    f"it has observation {sorted(obs)} and actions {sorted(act)}"
                )
        # Units: the same feature names can carry other units (so_follower with use_degrees=false).
        wrong = [
            (k, getattr(inner_cfg, k, None), v)
            for k, v in emb.robot_config
            if getattr(inner_cfg, k, None) != v
        ]
        if wrong:
            fixes = ", ".join(f'"{k}": {str(v).lower()}' for k, _, v in wrong)
            raise EmbodimentMismatchError(
                f"the {robot_type} robot has {', '.join(f'{k}={g}' for k, g, _ in wrong)}, but the {emb.name} "
                f"embodiment's joints are in {emb.joint_unit}: set {fixes} in --robot.inner"
            )
        return emb

    @property
    def is_calibrated(self) -> bool:
        return self.inner.is_calibrated

    def calibrate(self) -> None:
        self.inner.calibrate()

    def configure(self) -> None:
        self.inner.configure()

    def get_observation(self):
        obs = self.inner.get_observation()
        BUS.publish(
            obs,
            action_names=list(self.inner.action_features),
            embodiment=None if self.embodiment is None else self.embodiment.name,
        )
        return obs

    def send_action(self, action):
        return self.inner.send_action(action)

    def disconnect(self) -> None:
        self.inner.disconnect()
