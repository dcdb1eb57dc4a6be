"""lerobot-flowcontrol: steer frozen flow-matching policies through their flow's initial condition.

Importing the package (or any of its modules) registers nothing and sets nothing: LeRobot's CLIs
import the plugin entry module ``lerobot_policy_flowcontrol``, which calls
:func:`lerobot_flowcontrol.plugin.register`. The layers, lowest first: ``core`` (the steering
method, pure torch) and ``embodiment``; ``baselines``; ``policies``; ``teleop``; ``sim``; ``data``;
``robots`` / ``teleoperators`` (LeRobot's plugin classes); ``checkpoints``; ``experiments``; then
``plugin`` and ``cli``. See docs/architecture.md.
"""

__version__ = "0.1.0"
