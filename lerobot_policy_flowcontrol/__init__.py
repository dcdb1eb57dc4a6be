"""Entry module LeRobot imports by the distribution's name: it registers the plugin, nothing else."""

from lerobot_flowcontrol.plugin import register

register()
