"""The simulated DROID-like Panda as a LeRobot ``Robot`` (``--robot.type=flowcontrol_panda_sim``).

Observation: ``joint1.pos`` .. ``joint7.pos``, ``gripper.pos`` (0 open .. 1 closed) and the
``scene`` / ``wrist`` camera frames; action: ``joint1.vel`` .. ``joint7.vel``, ``gripper.pos``
(the 8-D DROID action). Every observation is also published on the observation bus with the
sim's facts (success test, trial number, object state) for the flow-control teleop.
"""

from __future__ import annotations

import time

import numpy as np
from lerobot.robots.robot import Robot

from lerobot_flowcontrol.sim.env import FlowControlPandaEnv
from lerobot_flowcontrol.teleop.bus import BUS
from lerobot_flowcontrol.teleop.control_rate import check_control_rate
from lerobot_flowcontrol.teleop.no_calibration import NeedsNoCalibration
from lerobot_flowcontrol.teleop.record_phases import watch_record_phases

from .config_flowcontrol_panda_sim import FlowControlPandaSimConfig

EMBODIMENT = FlowControlPandaEnv.embodiment


class FlowControlPandaSim(NeedsNoCalibration, Robot):
    config_class = FlowControlPandaSimConfig
    name = "flowcontrol_panda_sim"

    def __init__(self, config: FlowControlPandaSimConfig):
        super().__init__(config)
        self.config = config
        self.env: FlowControlPandaEnv | None = None
        self.cameras = dict.fromkeys(config.camera_names)
        self.trial = -1
        self._ended_at: float | None = None
        self._info: dict = {}
        self._obs: dict | None = None
        self._phases = watch_record_phases()
        self._seen_starts = 0

    @property
    def observation_features(self) -> dict:
        s = self.config.image_size
        return {
            **dict.fromkeys(EMBODIMENT.state_names, float),
            **dict.fromkeys(self.config.camera_names, (s, s, 3)),
        }

    @property
    def action_features(self) -> dict:
        return dict.fromkeys(EMBODIMENT.action_names(self.config.action_mode), float)

    @property
    def is_connected(self) -> bool:
        return self.env is not None

    def connect(self, calibrate: bool = True) -> None:
        check_control_rate(EMBODIMENT, what="the simulated robot")
        self.env = FlowControlPandaEnv(
            self.config.task,
            image_size=self.config.image_size,
            cameras=tuple(self.config.camera_names),
            action_mode=self.config.action_mode,
            gap_cm=self.config.gap_cm,
        )
        self._seen_starts = self._phases.episode_starts
        self._new_trial()

    def _new_trial(self) -> None:
        self.trial += 1
        self._obs, self._info = self.env.reset(seed=self.config.seed + self.trial)
        self._ended_at = None
        self._steps_in_trial = 0

    def get_observation(self) -> dict:
        now = time.monotonic()
        starts = self._phases.episode_starts
        hold = self.config.hold_after_end_s
        if starts > self._seen_starts:
            # lerobot-record began an episode: the first one keeps the trial made at connect.
            if self._seen_starts > 0 or self._steps_in_trial > 0:
                self._new_trial()
            self._seen_starts = starts
        elif hold is not None and self._ended_at is not None and now - self._ended_at >= hold:
            self._new_trial()
        o = self._obs
        obs = {n: float(v) for n, v in zip(EMBODIMENT.state_names, o["agent_pos"], strict=True)}
        for c, img in o.get("pixels", {}).items():
            obs[c] = img
        n = EMBODIMENT.n_joints
        BUS.publish(
            obs,
            embodiment=EMBODIMENT.name,
            q=o["agent_pos"][:n].astype(float),
            gripper=float(o["agent_pos"][n]),
            trial=self.trial,
            seed=self.config.seed + self.trial,
            is_success=bool(self._info.get("is_success", False)),
            info=dict(self._info),
            task=self.env.task_description,
            environment_state=o["environment_state"],
            action_names=list(self.action_features),
            env=self.env,
        )
        return obs

    def send_action(self, action: dict) -> dict:
        names = list(self.action_features)
        a = np.array([float(action[n]) for n in names])
        self._obs, _, terminated, truncated, self._info = self.env.step(a)
        self._steps_in_trial += 1
        if (terminated or truncated) and self._ended_at is None:
            self._ended_at = time.monotonic()
        return action

    def disconnect(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None
