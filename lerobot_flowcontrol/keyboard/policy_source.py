"""A key source as a policy's ``steering_source``: the one place keys become a policy input.

Used by the ``flowcontrol_keyboard`` teleop and by ``--policy.key_source`` (e.g. under
``lerobot-rollout``). The policy polls it once per control tick; it reads the keys, takes the joint
state from the observation bus, and returns the IK user action with the held keys as its
signature (what re-planning compares).
"""

from __future__ import annotations

import numpy as np

from lerobot_flowcontrol.bus import BUS, Published

from .command import KeyboardSteering, KeyboardSteeringConfig, SteeringInput
from .keys import KeySource, KeyState, make_key_source


def state_names(observation: dict) -> list[str]:
    """The robot's scalar observation entries, in order (what LeRobot packs into observation.state)."""
    return [k for k, v in observation.items() if not isinstance(v, np.ndarray) or v.ndim == 0]


def joint_state(pub: Published) -> tuple[np.ndarray, float]:
    """Arm joints (7,) and gripper of a published observation: the sim's exact values when it
    provides them, else the first seven scalar entries and ``gripper.pos``."""
    obs = pub.observation
    q = pub.extras.get("q")
    if q is None:
        q = [obs[k] for k in state_names(obs)[:7]]
    return np.asarray(q, dtype=float), float(pub.extras.get("gripper", obs.get("gripper.pos", 0.0)))


class KeyboardPolicySource:
    """Polls the keys once per call and returns the IK user action for the bus's latest joint state.

    ``last_keys`` / ``last_input`` keep the latest reading for whoever logs it (the teleop).
    """

    def __init__(self, keys: KeySource, steering: KeyboardSteering, horizon: int) -> None:
        self.keys = keys
        self.steering = steering
        self.horizon = max(1, horizon)
        self.last_keys = KeyState()
        self.last_input: SteeringInput | None = None
        self.keys.start()

    @classmethod
    def from_policy_config(cls, config) -> "KeyboardPolicySource":
        return cls(make_key_source(config.key_source, keymap=config.keymap),
                   KeyboardSteering(KeyboardSteeringConfig(speed=config.keyboard_speed,
                                                           action_space=config.keyboard_action_space)),
                   horizon=config.steering.tau)

    def restart(self) -> None:
        """A new episode: scripted keys start from their beginning."""
        if hasattr(self.keys, "reset_clock"):
            self.keys.reset_clock()

    def stop(self) -> None:
        self.keys.stop()

    def __call__(self) -> SteeringInput | None:
        self.last_keys = self.keys.poll()
        pub = BUS.latest()
        if pub is None:
            self.last_input = None
            return None
        q, gripper = joint_state(pub)
        self.last_input = self.steering.user_action(q, gripper, self.last_keys, self.horizon)
        return self.last_input
