"""The one exception root of the package: ``except FlowControlError`` catches every error it raises.

Each error also derives from the built-in it refines (``ValueError`` for bad input,
``RuntimeError`` for a state that cannot act), so callers that catch those keep working.
"""

from __future__ import annotations


class FlowControlError(Exception):
    """Root of every error raised by lerobot-flowcontrol."""


class SteeringInputError(FlowControlError, ValueError):
    """A steering input that cannot be used (wrong width, NaN, dims outside the action)."""


class SteeringUnavailableError(FlowControlError, RuntimeError):
    """Steering was asked for but the policy cannot do it (e.g. no action statistics)."""


class WeightsNotLoadedError(FlowControlError, RuntimeError):
    """A checkpoint's weights did not load (LeRobot would have returned a random policy)."""


class EmbodimentMismatchError(FlowControlError, ValueError):
    """A robot, policy or dataset does not fit the embodiment it is used with."""
