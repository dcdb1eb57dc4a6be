"""A transparent wrapper robot that publishes observations for the flow-control teleop and the
policy's key source, and logs the steering of the runner's dataset (as the simulated robots do).

At connect it checks that the inner robot carries an embodiment's joints and actions (by
feature name), so a robot that flow control cannot steer is refused before anything moves.
"""

from __future__ import annotations

from lerobot.robots.robot import Robot
from lerobot.robots.utils import make_robot_from_config

from lerobot_flowcontrol.data.steer_log import SteerRecorder
from lerobot_flowcontrol.embodiment import embodiment_for_robot
from lerobot_flowcontrol.teleop.bus import BUS

from .config_flowcontrol_tap import FlowControlTapConfig
from .sim_robot import log_tick


class FlowControlTap(Robot):
    config_class = FlowControlTapConfig
    name = "flowcontrol_tap"

    def __init__(self, config: FlowControlTapConfig):  # noqa: D107
        super().__init__(config)
        self.config = config
        # Made before the inner robot, so the tap's claim on the dataset's log comes first; its
        # width is the embodiment's, known at connect.
        self.recorder = SteerRecorder(action_dim=0)
        self.ticks = 0  # observations made, unless the inner robot counts its own (see teleop.bus)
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
        # Refused before the inner robot connects: nothing moves for a robot flow control cannot steer.
        self.embodiment = embodiment_for_robot(
            self.inner.observation_features,
            self.inner.action_features,
            self.config.inner_type,
            getattr(self.inner, "config", None),
            name=self.config.embodiment,
        )
        self.recorder.log.action_dim = len(self.inner.action_features)
        self.inner.connect(calibrate)

    @property
    def is_calibrated(self) -> bool:
        return self.inner.is_calibrated

    def calibrate(self) -> None:
        self.inner.calibrate()

    def configure(self) -> None:
        self.inner.configure()

    def get_observation(self):
        before = BUS.latest()
        obs = self.inner.get_observation()
        # An inner robot of this plugin (a simulated one) published its own facts just now: keep them.
        after = BUS.latest()
        inner_extras = after.extras if after is not None and after is not before else {}
        self.ticks += 1
        BUS.publish(
            obs,
            **{
                "tick": self.ticks,
                **inner_extras,
                "action_names": list(self.inner.action_features),
                "embodiment": None if self.embodiment is None else self.embodiment.name,
            },
        )
        return obs

    def send_action(self, action):
        log_tick(self.recorder)
        return self.inner.send_action(action)

    def disconnect(self) -> None:
        self.inner.disconnect()
        self.recorder.finish(self.name)
