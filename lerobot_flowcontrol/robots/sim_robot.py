"""What the plugin's simulated robots share: trials that follow ``lerobot-record``'s (and
``lerobot-rollout``'s episodic) episodes, each observation published on the observation bus with the
sim's facts (success test, trial number, object state) for the flow-control teleop and the
simulated operators, and the steering log of the runner's dataset
(:class:`~lerobot_flowcontrol.data.steer_log.SteerRecorder`).
"""

from __future__ import annotations

import logging
import time

import numpy as np
from lerobot.robots.robot import Robot

from lerobot_flowcontrol.data.journal import journal_for
from lerobot_flowcontrol.data.steer_log import SteerRecorder
from lerobot_flowcontrol.teleop.bus import BUS
from lerobot_flowcontrol.teleop.control_rate import check_control_rate
from lerobot_flowcontrol.teleop.no_calibration import NeedsNoCalibration
from lerobot_flowcontrol.teleop.record_phases import watch_record_phases


class SimulatedRobot(NeedsNoCalibration, Robot):
    """A MuJoCo env as a LeRobot robot. Subclasses name the ``embodiment``, build the env
    (:meth:`make_env`) and give the feature names; observations and actions are in the env's order.

    A fresh trial (scene reset, seed ``seed + trial``) starts at ``connect`` and at the start of
    every ``lerobot-record`` episode; under other loops, ``hold_after_end_s`` after the last one ended.
    """

    embodiment = None  # an Embodiment, set by each subclass
    # LeRobot 0.7's runners hold a robot while no action is ready (RTC, remote inference): the
    # simulated world then waits, as a real arm at rest would wait, so hold() is a tick not stepped.
    supports_command_hold = True

    def __init__(self, config):
        super().__init__(config)
        self.config = config
        self.env = None
        self.cameras = dict.fromkeys(config.camera_names)
        self.trial = -1
        self._logged_trial = -1
        self._ended_at: float | None = None
        self._info: dict = {}
        self._obs: dict | None = None
        self._phases = watch_record_phases()
        self._seen_starts = 0
        # Before the recorder: a dataset whose last recording crashed is refused before it is touched.
        self.journal = journal_for(self)
        self.recorder = SteerRecorder(len(self.action_features))
        self.ticks = 0  # observations made: a key source's clock (see teleop.bus)

    # -- subclass seams -------------------------------------------------------------------------
    def make_env(self):
        raise NotImplementedError

    @property
    def state_names(self) -> list[str]:
        return self.embodiment.state_names

    @property
    def observation_features(self) -> dict:
        s = self.config.image_size
        return {
            **dict.fromkeys(self.state_names, float),
            **dict.fromkeys(self.config.camera_names, (s, s, 3)),
        }

    def env_action(self, action: dict) -> tuple[np.ndarray, dict]:
        """The env's action vector for a robot action, and the action as sent (what ``send_action``
        returns, as a real robot returns the goal it actually sent)."""
        return np.array([float(action[n]) for n in self.action_features]), action

    @property
    def trial_success(self) -> bool:
        """Whether the current trial's success test passed at the last step."""
        return bool(self._info.get("is_success", False))

    # -- Robot ----------------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self.env is not None

    def connect(self, calibrate: bool = True) -> None:
        check_control_rate(self.embodiment, what="the simulated robot")
        self.env = self.make_env()
        self._seen_starts = self._phases.episode_starts
        self._new_trial()

    def _log_trial(self) -> None:
        """One line per trial, when it ends (or is cut short): how an unattended run
        (``lerobot-rollout``) went."""
        if self.trial < 0 or not getattr(self, "_steps_in_trial", 0) or self._logged_trial == self.trial:
            return
        self._logged_trial = self.trial
        info = self._info
        logging.info(
            f"{self.name}: trial {self.trial} (seed {self.config.seed + self.trial}): "
            f"{self._steps_in_trial} steps, reached {info.get('reached') or '-'}, "
            f"placed {info.get('placed') or '-'}, success {bool(info.get('is_success'))}"
        )

    def _new_trial(self) -> None:
        self._log_trial()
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
        obs = {n: float(v) for n, v in zip(self.state_names, o["agent_pos"], strict=True)}
        for c, img in o.get("pixels", {}).items():
            obs[c] = img
        n = self.embodiment.n_joints
        self.ticks += 1
        BUS.publish(
            obs,
            tick=self.ticks,
            embodiment=self.embodiment.name,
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
        if self.journal is not None:
            self.journal.observe(obs)
        return obs

    def send_action(self, action: dict) -> dict:
        log_tick(self.recorder)
        if self.journal is not None:
            self.journal.act(action)
        a, sent = self.env_action(action)
        reached_before = self._info.get("reached")
        self._obs, _, terminated, truncated, self._info = self.env.step(a)
        self._steps_in_trial += 1
        if self._info.get("reached") and not reached_before:
            # As it happens, in simulated steps: what an unattended run did, whatever the wall clock.
            logging.info(
                f"{self.name}: trial {self.trial} reached {self._info['reached']} at step {self._steps_in_trial}"
            )
        if (terminated or truncated) and self._ended_at is None:
            self._ended_at = time.monotonic()
            self._log_trial()
        return sent

    def hold(self) -> None:
        """Nothing moves until the next action (the sim is not stepped)."""

    def disconnect(self) -> None:
        self._log_trial()
        if self.env is not None:
            self.env.close()
            self.env = None
        if self.journal is not None:
            self.journal.close()
        self.recorder.finish(self.name)


def log_tick(recorder: SteerRecorder) -> None:
    """Log the tick ``send_action`` ends: the observation published last, with the key source's
    latest reading, the keys held (a policy that executes a chunk without polling every tick, or
    with no key source at all: the keys it last read, or an unsteered tick)."""
    pub = BUS.latest()
    # An observation is one tick, however many actions follow it (a return to the start pose).
    if pub is None or not recorder.attaches or pub.seq == recorder.last_seq:
        return
    recorder.last_seq = pub.seq
    reading = BUS.latest_steering()
    recorder.tick(
        pub.observation,
        pub.extras,
        None if reading is None else reading.keys,
        None if reading is None else reading.input,
    )
