"""The plugin's registration with LeRobot and gymnasium, in one place.

:func:`register` is what the plugin entry module (``lerobot_policy_flowcontrol``, which LeRobot's
CLIs import by the distribution's name) and ``lerobot-flowcontrol`` call. Importing this module
defines LeRobot's config types of the plugin (``@register_subclass``, LeRobot's convention):
policies ``pi05_fc``, ``pi0_fc``, ``smolvla_fc``, ``smallflow_fc``; robots ``flowcontrol_panda_sim``,
``flowcontrol_so101_sim``, ``flowcontrol_tap``; teleoperator ``flowcontrol_keyboard``; envs
``flowcontrol_panda``, ``flowcontrol_so101``.
:func:`register` then fills the package's own registries (key sources for ``--policy.key_source``,
the browser and simulated operator key sources, the gymnasium ids, the processor steps saved
pipelines name) and, when ``FLOWCONTROL_TINY_PI`` is set,
shrinks LeRobot's pi0 / pi0.5 to the tests' tiny size.
"""

from __future__ import annotations

from lerobot_flowcontrol import policies, robots, teleop, teleoperators, web
from lerobot_flowcontrol.policies.registry import register_processor_steps
from lerobot_flowcontrol.policies.tiny import maybe_apply_tiny_from_env
from lerobot_flowcontrol.sim import lerobot_env, operators, register_gym_envs

__all__ = ["register"]

_TYPES = (policies, robots, teleoperators, lerobot_env)  # imported for their LeRobot types


_registered = False


def register() -> None:
    """Fill the plugin's registries; later calls do nothing."""
    global _registered
    if _registered:
        return
    _registered = True
    register_processor_steps()
    teleop.register()
    web.register()
    operators.register()
    register_gym_envs()
    maybe_apply_tiny_from_env()
