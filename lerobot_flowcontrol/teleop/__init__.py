"""Keys to user actions: key sources, key maps, keys -> IK -> x_user, the policy-side source, the bus.

- :mod:`.keymaps`: what held keys mean (:class:`KeyState`).
- :mod:`.keys`: where keys come from (desktop, terminal, scripted, registered kinds).
- :mod:`.user_action`: keys -> Cartesian velocity -> IK -> the user action, per embodiment.
- :mod:`.policy_source`: a key source as a policy's steering source.
- :mod:`.bus`: how the plugin's robots share their observation with a teleop in the same process.
- :mod:`.record_phases`, :mod:`.control_rate`, :mod:`.no_calibration`: glue to LeRobot's runners.
"""

from lerobot_flowcontrol.policies.key_sources import register_steering_source
from lerobot_flowcontrol.policies.observation_sources import OBS_ENV_STATE, register_observation_source

from .bus import BUS
from .keymaps import COMMANDS, DEFAULT_KEYMAP, KEYMAPS, KeyState, get_keymap
from .keys import (
    DesktopKeySource,
    KeySource,
    KeySourceUnavailable,
    ScriptedKeySource,
    TerminalKeySource,
    make_key_source,
    register_key_source,
)
from .policy_source import KeyboardPolicySource, NoJointStateError
from .user_action import KeyboardSteering, KeyboardSteeringConfig, SteeringInput

__all__ = [
    "COMMANDS",
    "DEFAULT_KEYMAP",
    "KEYMAPS",
    "DesktopKeySource",
    "KeySource",
    "KeySourceUnavailable",
    "KeyState",
    "KeyboardPolicySource",
    "KeyboardSteering",
    "KeyboardSteeringConfig",
    "NoJointStateError",
    "ScriptedKeySource",
    "SteeringInput",
    "TerminalKeySource",
    "get_keymap",
    "make_key_source",
    "register_key_source",
]


def register() -> None:
    """Let ``--policy.key_source`` build keyboard sources, and policies read the object poses the
    simulated robots publish on the observation bus (called by the plugin entry module)."""
    register_steering_source("keys", KeyboardPolicySource.from_policy_config)
    register_observation_source(OBS_ENV_STATE, _published_environment_state)


def _published_environment_state():
    pub = BUS.latest()
    return None if pub is None else pub.extras.get("environment_state")
