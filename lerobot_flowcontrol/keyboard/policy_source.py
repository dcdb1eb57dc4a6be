"""A key source as a policy's ``steering_source`` (for loops without our teleop, e.g. lerobot-rollout)."""

from __future__ import annotations

import numpy as np

from lerobot_flowcontrol.bus import BUS

from .command import KeyboardSteering, KeyboardSteeringConfig, SteeringInput
from .keys import KeySource, make_key_source


class KeyboardPolicySource:
    """Polls the keys once per call and returns the IK user action for the bus's latest joint state."""

    def __init__(self, keys: KeySource, steering: KeyboardSteering, horizon: int) -> None:
        self.keys = keys
        self.steering = steering
        self.horizon = max(1, horizon)
        self.keys.start()

    @classmethod
    def from_policy_config(cls, config) -> "KeyboardPolicySource":
        return cls(make_key_source(config.key_source, keymap=config.keymap),
                   KeyboardSteering(KeyboardSteeringConfig(speed=config.keyboard_speed,
                                                           action_space=config.keyboard_action_space)),
                   horizon=config.steering.tau)

    def __call__(self) -> SteeringInput | None:
        state = self.keys.poll()
        pub = BUS.latest()
        if pub is None or "q" not in pub.extras:
            return None
        inp = self.steering.user_action(np.asarray(pub.extras["q"]), float(pub.extras.get("gripper", 0.0)), state, self.horizon)
        if inp is not None:
            inp.signature = state.held
        return inp
