"""Rival ways to steer a flow policy, for comparison with flow control: the tensor functions.

All three start from a *target chunk*: the policy's own unsteered sample (same noise) with the
user action written into the steered entries ``[:tau, dims]`` (:func:`target_chunk`), so they
need one extra chunk inference, which is part of their cost (:mod:`.strategies` runs them).

- ``partial`` (partial noising, SDEdit-style): noise the target to level ``gamma``
  (``x_gamma = gamma * noise + (1 - gamma) * target``, LeRobot's convention t = 1 noise) and run
  only the Euler steps from t = gamma to 0 (:func:`partial_start`). gamma = 1 is plain sampling,
  gamma = 0 executes the target. The paper's fidelity/conformity trade-off (its Sec. 2).
- ``inversion`` (flow inversion): integrate the ODE *backwards* from the target at t = 0 to
  t = 1 (:func:`invert`, Euler with the model's own velocity), then sample forward from that
  noise as usual. LeRobot has no inverse loop; this is the only Euler loop of our own, and only
  for this baseline.
- ``override``: execute the user action on the steered entries, the policy's sample elsewhere
  (:func:`override`).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from lerobot_flowcontrol.core.errors import SteeringInputError


def target_chunk(reference: Tensor, u_full: Tensor, mask: Tensor, scale: float = 1.0) -> Tensor:
    """The policy's own chunk with the (scaled, normalised) user action on the steered entries."""
    return torch.where(mask, scale * u_full.to(reference.dtype), reference)


def partial_start(gamma: float, num_steps: int) -> int:
    """How many leading Euler steps partial noising skips; gamma must lie on the step grid."""
    if not 0.0 <= gamma <= 1.0:
        raise SteeringInputError(f"partial noising gamma must be in [0, 1], got {gamma}")
    skip = (1.0 - gamma) * num_steps
    if abs(skip - round(skip)) > 1e-6:
        grid = ", ".join(f"{1 - k / num_steps:g}" for k in range(num_steps + 1))
        raise SteeringInputError(
            f"gamma={gamma} is not on the {num_steps}-step Euler grid; choose one of {grid}"
        )
    return int(round(skip))


def partial_noising(noise: Tensor, target: Tensor, gamma: float) -> Tensor:
    return gamma * noise + (1.0 - gamma) * target


def invert(velocity: Callable[[Tensor, Tensor], Tensor], x0: Tensor, num_steps: int) -> Tensor:
    """Euler from t = 0 (an action chunk) up to t = 1 (its noise): ``x <- x + v(x, t) / N``."""
    x = x0
    h = 1.0 / num_steps
    for k in range(num_steps):
        t = torch.full((x.shape[0],), k * h, dtype=torch.float32, device=x.device)
        x = x + h * velocity(x, t)
    return x


def override(actions: Tensor, u_full: Tensor, mask: Tensor, scale: float = 1.0) -> Tensor:
    return torch.where(mask, scale * u_full.to(actions.dtype), actions)
