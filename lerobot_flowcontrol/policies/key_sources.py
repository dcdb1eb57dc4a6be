"""How ``--policy.key_source`` finds its steering source without the policies importing teleop.

A builder takes the policy's config and returns a steering source: a callable polled once per
control tick with the observation the policy received, in robot units (``{"observation.state":
...}``, possibly empty), that returns the current raw user action (or an object with ``.action`` /
``.dims`` / ``.signature``), or None. The teleop layer registers the keyboard builder; the plugin entry
module (``lerobot_policy_flowcontrol``, which LeRobot's CLIs import) makes sure it is registered.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from lerobot_flowcontrol.core.errors import SteeringUnavailableError

SteeringSource = Callable[[dict], Any]
SourceBuilder = Callable[[Any], SteeringSource]

_BUILDERS: dict[str, SourceBuilder] = {}


def register_steering_source(name: str, builder: SourceBuilder) -> None:
    """Register ``builder(policy_config) -> source`` under ``name`` (re-registering replaces it)."""
    _BUILDERS[name] = builder


def build_steering_source(config, name: str = "keys") -> SteeringSource:
    if name not in _BUILDERS:
        raise SteeringUnavailableError(
            f"--policy.key_source={config.key_source!r} needs the plugin's key sources, which are not loaded: "
            "`import lerobot_policy_flowcontrol` first (LeRobot's CLIs do it themselves)"
        )
    return _BUILDERS[name](config)
