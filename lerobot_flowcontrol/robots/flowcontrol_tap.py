"""A transparent wrapper robot that publishes observations for the flow-control teleop and the
policy's key source, and logs the steering of the runner's dataset (as the simulated robots do).

At connect it checks that the inner robot carries an embodiment's joints and actions (by
feature name), so a robot that flow control cannot steer is refused before anything moves.

With ``--robot.key_source`` the person's keys live here, for a policy served remotely
(``lerobot-policy-server`` through ``lerobot-flowcontrol policy-server``, driven by
``lerobot-rollout --inference.type=remote``, which takes no ``--policy``). Each observation then
carries the user action made from it (keys -> IK on this very observation) as declared
components of ``observation.state`` (:mod:`lerobot_flowcontrol.teleop.remote_steering`), and each
action the epoch of keys its chunk was sampled for: an action of an earlier epoch is not executed
(the robot holds), so a key change takes effect with the first chunk sampled for the new keys.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from lerobot.robots.robot import Robot
from lerobot.robots.utils import make_robot_from_config

from lerobot_flowcontrol.core.errors import FlowControlRuntimeError, InvalidInputError
from lerobot_flowcontrol.data.journal import journal_for
from lerobot_flowcontrol.data.steer_log import SteerRecorder
from lerobot_flowcontrol.embodiment import embodiment_for_robot
from lerobot_flowcontrol.teleop import remote_steering
from lerobot_flowcontrol.teleop.bus import BUS
from lerobot_flowcontrol.teleop.control_rate import check_control_rate
from lerobot_flowcontrol.teleop.policy_source import KeyboardPolicySource

from .config_flowcontrol_tap import FlowControlTapConfig
from .sim_robot import SimulatedRobot, log_tick

logger = logging.getLogger(__name__)


class FlowControlTap(Robot):
    config_class = FlowControlTapConfig
    name = "flowcontrol_tap"

    def __init__(self, config: FlowControlTapConfig):  # noqa: D107
        super().__init__(config)
        self.config = config
        # Claimed before the inner robot is made: the tap's observations and actions are recorded.
        self.journal = journal_for(self)
        # Made before the inner robot, so the tap's claim on the dataset's log comes first; its
        # width is the embodiment's, known at connect.
        self.recorder = SteerRecorder(action_dim=0)
        self.ticks = 0  # observations made, unless the inner robot counts its own (see teleop.bus)
        self.inner = make_robot_from_config(config.inner_config())
        self.robot_type = self.inner.name
        self.cameras = getattr(self.inner, "cameras", {})
        self.embodiment = None
        self.source: KeyboardPolicySource | None = None
        # Re-plans asked for so far (key changes and escalation rises): what each action's
        # steer.epoch must equal to run.
        self.epoch = 0
        self.key_changes = 0  # of them, changes of the keys themselves (what the latency is of)
        self._keys: tuple = ((0.0, 0.0, 0.0), None, 0.0)  # what the keys ask for: direction, gripper, level
        self._trial = None  # the inner simulated robot's trial the escalation belongs to
        self._changed_at: float | None = None
        self._last_sent: dict | None = None
        self._measured: dict | None = None
        #: seconds from the tick the keys changed to the first executed action sampled for them
        self.latency: list[float] = []
        self.skipped = 0  # actions of an earlier epoch, not executed
        # The wire's component names, fixed by the inner robot and the config: made once, not per tick.
        self._action_names = list(self.inner.action_features)
        self._rider_names = self._riders() if self.steers else []
        self._steer_names = (
            remote_steering.steer_names(self._action_names, config.steer_horizon) if self.steers else []
        )
        # Its last position targets are what hold() resends when the inner robot has no hold of its own.
        self._holds_positions = self.inner.supports_position_hold and not self.inner.supports_command_hold

    @property
    def steers(self) -> bool:
        return self.config.key_source is not None

    def _riders(self) -> list[str]:
        if not self.config.environment_state:
            return []
        if not isinstance(self.inner, SimulatedRobot):
            raise InvalidInputError(
                "--robot.environment_state sends a simulated robot's object poses; the inner robot "
                f"{self.config.inner_type!r} is not one of the plugin's simulated robots"
            )
        from lerobot_flowcontrol.sim.lerobot_env import env_state_dim

        cfg = self.inner.config
        width = env_state_dim(cfg.task, getattr(cfg, "gap_cm", 4), self.inner.embodiment.name)
        return remote_steering.rider_names("observation.environment_state", width)

    @property
    def observation_features(self) -> dict:
        inner = self.inner.observation_features
        if not self.steers:
            return inner
        scalars = {k: v for k, v in inner.items() if v is float}
        # LeRobot packs the scalars into observation.state in this order: the joints first.
        return {
            **scalars,
            **dict.fromkeys([*self._rider_names, *self._steer_names], float),
            **{k: v for k, v in inner.items() if v is not float},
        }

    @property
    def action_features(self) -> dict:
        if not self.steers:
            return self.inner.action_features
        return {**self.inner.action_features, remote_steering.EPOCH: float}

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
        self.recorder.log.action_dim = len(self._action_names)
        if self.steers:
            # The keys' clock and the user action's horizon are the embodiment's control ticks.
            check_control_rate(self.embodiment, what="the flowcontrol_tap key source")
            if self.recorder.root is not None:
                # LeRobot would record the wire layout (the steering inside observation.state, the
                # epoch in the action, the held-through stale actions as executed), not the robot's.
                raise InvalidInputError(
                    "--robot.key_source steers a remotely served policy and cannot record a dataset: "
                    "record with the policy in this process (lerobot-rollout --policy.path=... "
                    "--policy.key_source=..., or lerobot-record with --teleop.type=flowcontrol_keyboard)"
                )
            self.source = KeyboardPolicySource.build(
                self.embodiment,
                self.config.key_source,
                keymap=self.config.keymap,
                speed=self.config.keyboard_speed,
                action_space=self.config.keyboard_action_space
                or self.embodiment.action_space_of(self._action_names),
                horizon=self.config.steer_horizon,
                escalation=self.config.escalation,
            )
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
        if self._holds_positions:
            self._measured = {k: float(obs[k]) for k in self._action_names if k in obs}
        # An inner robot of this plugin (a simulated one) published its own facts just now: keep them.
        after = BUS.latest()
        inner_extras = after.extras if after is not None and after is not before else {}
        self.ticks += 1
        BUS.publish(
            obs,
            **{
                "tick": self.ticks,
                **inner_extras,
                "action_names": self._action_names,
                "embodiment": None if self.embodiment is None else self.embodiment.name,
            },
        )
        if not self.steers:
            if self.journal is not None:
                self.journal.observe(obs)
            return obs
        return {**obs, **self._steering(after if after is not before else None)}

    def _steering(self, inner_pub) -> dict[str, float]:
        """This tick's steering components: the keys read once, the user action for these joints."""
        trial = None if inner_pub is None else inner_pub.extras.get("trial")
        if trial != self._trial:  # a new simulated episode: the escalation starts from 0
            self._trial = trial
            self.source.steering.reset()
        state = self.source.read_keys()
        inp = self.source.user_action()
        # What the keys ask of the arm (a key that does not steer, a y / n label, changes no chunk),
        # and the escalation level: a rise re-plans, as a key change does; a fall does not, since
        # holding the arm for a fresh chunk would read as not following and raise it again.
        level = 0.0 if inp is None else inp.level
        keys = (tuple(np.round(state.direction, 6)), state.gripper)
        if keys != self._keys[:2] or level > self._keys[2]:
            self.epoch += 1
            if keys != self._keys[:2]:
                self.key_changes += 1
                self._changed_at = time.perf_counter()
            # A rise before the keys' first action arrived: that action is the newer epoch's.
        self._keys = (*keys, level)
        riders = {}
        if self._rider_names:
            env_state = None if inner_pub is None else inner_pub.extras.get("environment_state")
            if env_state is None or len(env_state) != len(self._rider_names):
                raise InvalidInputError(
                    f"the inner robot published no environment_state of {len(self._rider_names)} values to send"
                )
            riders = dict(zip(self._rider_names, np.asarray(env_state, dtype=float).tolist(), strict=True))
        values = remote_steering.encode(inp, self.epoch, len(self._action_names), self.config.steer_horizon)
        return {**riders, **dict(zip(self._steer_names, values, strict=True))}

    def send_action(self, action):
        log_tick(self.recorder)
        if self.journal is not None:
            self.journal.act(action)
        if not self.steers:
            self._last_sent = self.inner.send_action(action)
            return self._last_sent
        action = dict(action)
        epoch = action.pop(remote_steering.EPOCH, None)
        if epoch is None:  # not the policy's: the runner's own command (a return to the start pose)
            self._last_sent = self.inner.send_action(action)
            return self._last_sent
        if round(float(epoch)) != self.epoch:
            # Sampled for keys no longer held: the robot holds until a chunk for these arrives.
            self.skipped += 1
            self.hold()
            return {**(self._last_sent or action), remote_steering.EPOCH: float(epoch)}
        if self._changed_at is not None:
            self.latency.append(time.perf_counter() - self._changed_at)
            self._changed_at = None
        self._last_sent = self.inner.send_action(action)
        return {**self._last_sent, remote_steering.EPOCH: float(epoch)}

    @property
    def supports_command_hold(self) -> bool:
        # The inner robot's own hold, else its position hold, which the tap then does (a stale
        # action holds too).
        return self.inner.supports_command_hold or self.inner.supports_position_hold

    @property
    def supports_position_hold(self) -> bool:
        return False  # held through hold(): LeRobot's position hold would bypass the epoch check

    def hold(self) -> None:
        """The inner robot's own hold, else its last position targets again (before any, the
        measured ones)."""
        inner = self.inner
        if inner.supports_command_hold:
            inner.hold()
            return
        if not inner.supports_position_hold:
            raise FlowControlRuntimeError(f"{self.name}: the inner robot {inner.name!r} declares no hold")
        target = self._last_sent or self._measured
        if target is None:
            raise FlowControlRuntimeError(f"{self.name}: nothing to hold before the first observation")
        self._last_sent = inner.send_action(dict(target))

    def disconnect(self) -> None:
        if self.source is not None:
            self.source.stop()
            self._report()
        self.inner.disconnect()
        if self.journal is not None:
            self.journal.close()
        self.recorder.finish(self.name)

    def _report(self) -> None:
        """One line: how fast key changes reached the robot, and how many stale actions it held through."""
        lat = np.asarray(self.latency) * 1000
        timing = f"mean {lat.mean():.1f} ms, p95 {np.percentile(lat, 95):.1f} ms" if lat.size else "none"
        logger.info(
            f"{self.name}: {self.key_changes} key changes, {lat.size} reached the robot; key-to-action latency "
            f"{timing}; {self.skipped} actions sampled for earlier keys not executed"
        )
