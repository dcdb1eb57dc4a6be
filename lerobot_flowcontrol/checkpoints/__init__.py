"""Checkpoints: converting pi0 / pi0.5 to steerable types, the shipped ones, and weight averaging."""

from .shipped import available_checkpoints, checkpoint_path, policy_path

__all__ = ["available_checkpoints", "checkpoint_path", "policy_path"]
