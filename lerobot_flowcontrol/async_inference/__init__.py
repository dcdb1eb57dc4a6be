"""Flow control through LeRobot's async inference: a gRPC policy server next to the GPU, a robot
client next to the robot and the person.

The person sits at the client. Its key source and the embodiment's IK turn the held keys into the
user action, which travels with each observation (extra entries of LeRobot's raw observation, which
LeRobot's own conversion ignores); the server steers the policy's chunk with it. Both ends are
LeRobot's classes, subclassed at their declared steps:

- :class:`~.policy_server.FlowControlPolicyServer`: takes the steering input and the sim's object
  poses off the observation, samples the chunk steered, tags its actions with the keys they were
  made for, and lets an observation whose keys changed through LeRobot's "too similar" filter;
- :class:`~.robot_client.FlowControlRobotClient`: polls the keys every control tick and, when
  they change, drops its queued actions, sends the observation at once and executes only actions
  made for the current keys (as a local policy re-plans on a key change).

``lerobot-flowcontrol policy-server`` / ``robot-client`` start them with LeRobot's own flags.
LeRobot's server accepts a fixed list of policy types (``async_inference.constants``); these
commands add the plugin's types to it in their own process (:func:`allow_plugin_policies`).
Importing the two modules imports LeRobot's, whose loggers open a file under ``./logs`` (LeRobot's
``get_logger``); only those commands import them.
"""

from __future__ import annotations

#: Raw-observation entries the client adds (LeRobot's conversion keeps only features it knows).
# {"action": (T, A) robot units or None, "dims": [...], "keys": the held keys}; None without a key source
STEER_KEY = "flowcontrol.steer"
ENV_STATE_KEY = "flowcontrol.environment_state"  # the simulated robot's object poses, if it has them
#: Attribute of each returned ``TimedAction``: the held keys its chunk was sampled for.
KEYS_ATTR = "flowcontrol_keys"

PLUGIN_POLICIES = ("smallflow_fc", "pi05_fc", "pi0_fc", "smolvla_fc")


def allow_plugin_policies() -> None:
    """Add the plugin's steerable types to LeRobot's async-inference allow-list, in this process."""
    from lerobot.async_inference import constants

    for name in PLUGIN_POLICIES:
        if name not in constants.SUPPORTED_POLICIES:
            constants.SUPPORTED_POLICIES.append(name)


def keys_signature(held) -> tuple[str, ...]:
    """The held commands as what travels and is compared (sorted, hashable, picklable)."""
    return tuple(sorted(held or ()))
