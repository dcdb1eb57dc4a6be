"""Entry module LeRobot imports by the distribution's name; it only registers the plugin."""

import lerobot_flowcontrol  # noqa: F401
