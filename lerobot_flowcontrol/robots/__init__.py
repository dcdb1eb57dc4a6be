"""Robots of the plugin: the simulated Panda and SO-101, and a tap that publishes any robot's
observations."""

from .config_flowcontrol_panda_sim import FlowControlPandaSimConfig
from .config_flowcontrol_so101_sim import FlowControlSO101SimConfig
from .config_flowcontrol_tap import FlowControlTapConfig

__all__ = ["FlowControlPandaSimConfig", "FlowControlSO101SimConfig", "FlowControlTapConfig"]
