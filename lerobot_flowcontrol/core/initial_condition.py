"""The steered initial condition: which entries are steered, and the user action written into them.

Shapes. ``noise`` is ``(B, chunk, D)`` where ``D`` is the model's padded action width
(``max_action_dim``); the user action ``u`` is already in the policy's *normalised* action space,
either ``(B, A)`` (one action, held over the first ``tau`` steps) or ``(B, T, A)`` with ``A <= D``.
Only entries ``[:, :tau, dims]`` are touched; padding dims always keep their noise.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import torch
from torch import Tensor

from .config import SteeringConfig
from .errors import SteeringInputError


def resolve_dims(cfg: SteeringConfig, action_dim: int, default_dims: Sequence[int] = ()) -> list[int]:
    """Action dims that are steered, checked against the real action width ``action_dim``.

    ``cfg.dims`` when given, else ``default_dims`` (the embodiment's arm dims) clipped to the width.
    """
    dims = list(cfg.dims) if cfg.dims else [d for d in default_dims if d < action_dim]
    bad = [d for d in dims if d >= action_dim]
    if bad:
        raise SteeringInputError(
            f"steering dims {bad} are outside the action (width {action_dim}); "
            f"choose dims in 0..{action_dim - 1}"
        )
    return dims


def steer_mask(shape: tuple[int, int, int], tau: int, dims: list[int], device=None, start: int = 0) -> Tensor:
    """Boolean mask of shape ``(1, chunk, D)`` that is True on the steered entries
    ``[start : start + tau, dims]`` (``start``: the steps the chunk does not execute, e.g. RTC's
    inference delay)."""
    _, chunk, width = shape
    mask = torch.zeros(1, chunk, width, dtype=torch.bool, device=device)
    if tau > 0 and dims and start < chunk:
        mask[:, start : min(start + tau, chunk), dims] = True
    return mask


def expand_user_action(u: Tensor, shape: tuple[int, int, int], start: int = 0) -> Tensor:
    """Broadcast a user action ``(B, A)`` or ``(B, T, A)`` to the noise shape ``(B, chunk, D)``.

    Steps beyond ``T`` repeat the last given step; dims beyond ``A`` are zero (they are never in
    the mask because :func:`resolve_dims` keeps dims below ``A``). With ``start``, the user
    action's first step lands at chunk step ``start`` (the steps before it repeat it and are
    outside the mask).
    """
    batch, chunk, width = shape
    if u.dim() == 2:
        u = u[:, None, :]
    if u.dim() != 3:
        raise SteeringInputError(f"user action must be (B, A) or (B, T, A), got shape {tuple(u.shape)}")
    if u.shape[0] not in (1, batch):
        raise SteeringInputError(f"user action batch {u.shape[0]} does not match the noise batch {batch}")
    if u.shape[-1] > width:
        raise SteeringInputError(
            f"user action has {u.shape[-1]} dims but the model's action width is {width}"
        )
    steps = u.shape[1]
    out = torch.zeros(u.shape[0], chunk, width, dtype=u.dtype, device=u.device)
    if steps == 1:  # one held action (the keyboard): a broadcast copy, no concatenation
        out[..., : u.shape[-1]] = u
    else:
        if steps < chunk:
            u = torch.cat([u, u[:, -1:].expand(-1, chunk - steps, -1)], dim=1)
        out[..., : u.shape[-1]] = u[:, :chunk]
    if 0 < start < chunk:
        out = torch.cat([out[:, :1].expand(-1, start, -1), out[:, : chunk - start]], dim=1)
    return out.expand(batch, -1, -1)


def initial_condition(noise: Tensor, u_full: Tensor, mask: Tensor, cfg: SteeringConfig) -> Tensor:
    """The steered initial condition (LeRobot's ``x_{t=1}``): noise with the user action written in.

    ``u_full`` has the noise's shape (see :func:`expand_user_action`); entries outside ``mask``
    are exactly the noise.
    """
    u_full = u_full.to(dtype=noise.dtype, device=noise.device)
    target = cfg.scale * u_full if cfg.mode == "set" else noise + cfg.scale * u_full
    return torch.where(mask, target, noise)


def check_user_action(u: Tensor, action_dim: int, cfg: SteeringConfig) -> Tensor | None:
    """Validate a raw user action; return it, or None when it must be ignored (``on_invalid``)."""
    if u.shape[-1] != action_dim:
        raise SteeringInputError(
            f"steering input has {u.shape[-1]} dims but the policy's action has {action_dim}; "
            "give one value per action dim in the robot's units"
        )
    if not bool(torch.isfinite(u).all()):
        if cfg.on_invalid == "ignore":
            warnings.warn(
                "steering input has NaN/inf entries; ignored, chunk sampled unsteered", stacklevel=3
            )
            return None
        raise SteeringInputError(
            "steering input has NaN or infinite entries; fix the source, or set "
            "steering.on_invalid='ignore' to run unsteered instead"
        )
    return u
