"""Rival ways to steer a flow policy (partial noising, flow inversion, override), for comparison."""

from .strategies import BASELINE_STRATEGIES, Inversion, Override, PartialNoising
from .targets import invert, override, partial_noising, partial_start, target_chunk

__all__ = [
    "BASELINE_STRATEGIES",
    "Inversion",
    "Override",
    "PartialNoising",
    "invert",
    "override",
    "partial_noising",
    "partial_start",
    "target_chunk",
]
