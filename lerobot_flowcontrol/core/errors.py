"""The one exception root of the package: ``except FlowControlError`` catches every error it raises.

Each error also derives from the built-in it refines (``ValueError`` for bad input,
``RuntimeError`` for a state that cannot act), so callers that catch those keep working.
"""

from __future__ import annotations


class FlowControlError(Exception):
    """Root of every error raised by lerobot-flowcontrol."""


class InvalidInputError(FlowControlError, ValueError):
    """A value, option, file or feature that cannot be used; the message says what to use instead."""


class InvalidTypeError(FlowControlError, TypeError):
    """An argument of a type the function cannot take."""


class MissingInputError(FlowControlError, KeyError):
    """Something the call needs (a batch key, a feature, an observation) is not there."""


class InputNotFoundError(FlowControlError, FileNotFoundError):
    """A file or folder the call reads does not exist (or is not what it should be)."""


class OutputExistsError(FlowControlError, FileExistsError):
    """The output already exists; nothing was overwritten (pass the overwrite option to replace it)."""


class FlowControlRuntimeError(FlowControlError, RuntimeError):
    """A state in which the call cannot act (e.g. a tool or a device that is not there)."""


class SteeringInputError(InvalidInputError):
    """A steering input that cannot be used (wrong width, NaN, dims outside the action)."""


class SteeringUnavailableError(FlowControlError, RuntimeError):
    """Steering was asked for but the policy cannot do it (e.g. no action statistics)."""


class WeightsNotLoadedError(FlowControlError, RuntimeError):
    """A checkpoint's weights did not load (LeRobot would have returned a random policy)."""


class EmbodimentMismatchError(InvalidInputError):
    """A robot, policy or dataset does not fit the embodiment it is used with."""
