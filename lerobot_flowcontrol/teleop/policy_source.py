"""A key source as a policy's ``steering_source``: the one place keys become a policy input.

Used by the ``flowcontrol_keyboard`` teleop and by ``--policy.key_source`` (``lerobot-rollout``,
``lerobot-eval``). The policy polls it once per control tick with the observation it receives
(``observation.state`` in robot units); it reads the keys, takes the joint state, and returns the
IK user action with the held keys as its signature (what re-planning compares). The joint state
comes from the observation bus when one of the plugin's robots publishes it (the sim's exact
values, and the robot's embodiment is checked), else from the policy's own ``observation.state``
(``lerobot-eval``, or any runner whose robot is not the plugin's). With neither there is no joint
state to steer from, and it fails loudly instead of returning nothing.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from lerobot.utils.constants import OBS_STATE

from lerobot_flowcontrol.core.config import EscalationConfig
from lerobot_flowcontrol.core.errors import (
    EmbodimentMismatchError,
    FlowControlError,
    SteeringUnavailableError,
)
from lerobot_flowcontrol.embodiment import Embodiment, get_embodiment

from .bus import BUS, Published
from .control_rate import check_control_rate
from .keymaps import KeyState
from .keys import KeySource, make_key_source
from .user_action import KeyboardSteering, KeyboardSteeringConfig, SteeringInput


class NoJointStateError(FlowControlError, RuntimeError):
    """A key source has no robot joint state to turn keys into a user action."""


def _check_embodiment(pub: Published, embodiment: Embodiment) -> None:
    published = pub.extras.get("embodiment")
    if published is not None and published != embodiment.name:
        raise EmbodimentMismatchError(
            f"the robot publishes a {published} observation but the policy acts for the {embodiment.name} "
            "embodiment: use a policy trained for this robot"
        )


def joint_state(pub: Published, embodiment: Embodiment) -> tuple[np.ndarray, float]:
    """Arm joints and gripper of a published observation: the sim's exact values when it provides
    them, else the embodiment's joint features read by name."""
    _check_embodiment(pub, embodiment)
    q = pub.extras.get("q")
    if q is not None:
        return np.asarray(q, dtype=float), float(pub.extras["gripper"])
    return embodiment.joint_state(pub.observation)


class KeyboardPolicySource:
    """Polls the keys once per call and returns the IK user action for the bus's latest joint state.

    ``last_keys`` / ``last_input`` keep the latest reading for whoever logs it (the teleop).
    """

    def __init__(self, keys: KeySource, steering: KeyboardSteering, horizon: int) -> None:
        self.keys = keys
        self.steering = steering
        self.embodiment = steering.embodiment
        self.horizon = max(1, horizon)
        self.last_keys = KeyState()
        self.last_input: SteeringInput | None = None
        self._tick: int | None = None  # the robot's tick the keys were last read at
        self._ticks_read = 1  # control ticks the last read advanced (the escalation's clock)
        self.keys.start()

    @classmethod
    def build(
        cls,
        embodiment: Embodiment,
        key_source: str,
        *,
        keymap: str,
        speed: float | None,
        action_space: str | None,
        horizon: int,
        escalation: EscalationConfig | None = None,
    ) -> KeyboardPolicySource:
        """Keys of ``key_source`` (at the embodiment's rate) through its IK, escalating as the
        policy's ``steering.escalation`` says; the teleop, ``--policy.key_source`` and the tap all
        build their source here."""
        keys = make_key_source(key_source, fps=embodiment.control_hz, keymap=keymap)
        steering = KeyboardSteering(
            embodiment, KeyboardSteeringConfig(speed=speed, action_space=action_space, escalation=escalation)
        )
        return cls(keys, steering, horizon=horizon)

    @classmethod
    def from_policy_config(cls, config) -> KeyboardPolicySource:
        """The source ``--policy.key_source`` asks for (registered with the policies by the plugin)."""
        emb = get_embodiment(config.embodiment)
        check_control_rate(emb, what=f"the {config.type} policy")
        return cls.build(
            emb,
            config.key_source,
            keymap=config.keymap,
            speed=config.keyboard_speed,
            action_space=config.keyboard_action_space,
            horizon=config.steering.tau,
            escalation=config.steering.escalation,
        )

    @property
    def level(self) -> float:
        """The escalation level of the last reading (0: plain flow control)."""
        return self.steering.level

    def restart(self) -> None:
        """A new episode: scripted keys start from their beginning, the escalation from 0."""
        self._tick = None
        self.steering.reset()
        if hasattr(self.keys, "reset_clock"):
            self.keys.reset_clock()

    def stop(self) -> None:
        self.keys.stop()

    def joint_state(self, observation: Mapping | None = None) -> tuple[np.ndarray, float]:
        pub = BUS.latest()
        if pub is not None and (pub.extras.get("q") is not None or pub.observation):
            return joint_state(pub, self.embodiment)
        if pub is not None:  # an env's publication (lerobot-eval): the scene, not the joints
            _check_embodiment(pub, self.embodiment)
        state = None if observation is None else observation.get(OBS_STATE)
        if state is None:
            raise NoJointStateError(
                "the key source has no joint state to steer from: nothing publishes the robot's observation, "
                "and the policy's observation gives no observation.state in robot units (it has none, or the "
                "checkpoint's policy_preprocessor has no observation.state statistics to un-normalise it). "
                "Use --robot.type=flowcontrol_panda_sim or flowcontrol_so101_sim, or wrap your robot: "
                '--robot.type=flowcontrol_tap --robot.inner=\'{"type": "<your robot>", ...}\''
            )
        state = np.asarray(state.detach().cpu() if hasattr(state, "detach") else state, dtype=float)
        return self.embodiment.joint_state_from_vector(state[0] if state.ndim > 1 else state)

    def read_keys(self, observation: Mapping | None = None, ticks: int = 1) -> KeyState:
        """Poll the keys once per control tick that passed (``ticks``); the last poll is what is held."""
        state = None if observation is None else observation.get(OBS_STATE)
        if state is not None and np.ndim(state) > 1 and state.shape[0] != 1:
            # Before the keys are read: a simulated operator would watch just one of the envs.
            raise SteeringUnavailableError(
                f"one key source steers one robot, but the policy receives a batch of {state.shape[0]} "
                "observations: run lerobot-eval with --eval.batch_size=1 when steering"
            )
        for _ in range(ticks):
            self.last_keys = self.keys.poll()
        self._ticks_read = ticks
        return self.last_keys

    def user_action(self, observation: Mapping | None = None) -> SteeringInput | None:
        """The user action of the keys last read, for the joint state of ``observation`` (or the bus's)."""
        q, gripper = self.joint_state(observation)
        ticks, self._ticks_read = self._ticks_read, 0  # a second call in the same tick: no time passed
        self.last_input = self.steering.user_action(q, gripper, self.last_keys, self.horizon, ticks)
        BUS.publish_steering(self.last_keys, self.last_input, self.steering.level)
        return self.last_input

    def __call__(self, observation: Mapping | None = None) -> SteeringInput | None:
        """The policy's poll. The key source's clock follows the robot's control ticks, not the
        policy's calls: under RTC the policy samples several chunks a tick, or one every few ticks,
        and a scripted schedule (or a simulated operator) must keep the robot's time."""
        pub = BUS.latest()
        tick = None if pub is None else pub.extras.get("tick")
        if tick is None:  # no robot counts ticks (the harness): one call is one tick
            self.read_keys(observation)
        elif tick != self._tick:
            self.read_keys(observation, 1 if self._tick is None else max(1, tick - self._tick))
            self._tick = tick
        return self.user_action(observation)
