"""The seam between a policy and a way of steering it: a :class:`FlowSampler` and a strategy.

A policy exposes its own chunk sampling as a :class:`FlowSampler`: ``sample(noise, hook)`` runs the
policy's unchanged Euler loop from ``noise`` (LeRobot's ``x`` at t = 1), and ``hook`` (a
:data:`VelocityHook`) wraps each step's velocity call. A strategy, chosen by ``steering.mode``,
turns the noise and the user action into one chunk through that interface only. Flow control
itself (``set`` / ``add``) is :class:`FlowControl`; the rival methods live in
:mod:`lerobot_flowcontrol.baselines`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from torch import Tensor

from .config import SteeringConfig
from .initial_condition import initial_condition
from .velocity import SteeredVelocity, SteeringDiagnostics

#: ``hook(denoise_step, args, kwargs) -> velocity``: wraps one Euler step's velocity call; it calls
#: ``denoise_step(*args, **kwargs)`` itself (or does not, to skip a step).
VelocityHook = Callable[[Callable[..., Tensor], tuple, dict], Tensor]


class FlowSampler(Protocol):
    num_steps: int

    def sample(self, noise: Tensor, hook: VelocityHook | None = None) -> Tensor:
        """The policy's chunk (real action dims) from ``noise`` of shape ``(B, chunk, max_action_dim)``."""
        ...


@dataclass
class SteeredChunk:
    """One chunk and its diagnostics (a callable: computed only when someone reads them)."""

    actions: Tensor
    diagnostics: Callable[[], SteeringDiagnostics]


class SteeringStrategy(Protocol):
    def sample(
        self, sampler: FlowSampler, noise: Tensor, u_full: Tensor, mask: Tensor, cfg: SteeringConfig
    ) -> SteeredChunk: ...


class FlowControl:
    """The paper's method: the user action in the initial condition, the K-step push per step."""

    def sample(
        self, sampler: FlowSampler, noise: Tensor, u_full: Tensor, mask: Tensor, cfg: SteeringConfig
    ) -> SteeredChunk:
        x_init = initial_condition(noise, u_full, mask, cfg)
        steer = SteeredVelocity(u_full, mask, cfg, sampler.num_steps)
        apply = steer.apply

        def hook(denoise_step, args, kwargs):
            return apply(denoise_step(*args, **kwargs))

        actions = sampler.sample(x_init, hook)
        a = actions.shape[-1]
        return SteeredChunk(
            actions, functools.partial(steer.diagnostics, x_init[..., :a], actions, mask[..., :a])
        )
