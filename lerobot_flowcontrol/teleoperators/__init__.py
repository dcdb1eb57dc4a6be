"""Teleoperators of the plugin: ``flowcontrol_keyboard`` (a steered policy driven by keys)."""

from .config_flowcontrol_keyboard import FlowControlKeyboardConfig

__all__ = ["FlowControlKeyboardConfig"]
