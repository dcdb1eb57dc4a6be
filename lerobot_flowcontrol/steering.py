"""Flow steering: the whole method, as pure tensor functions (no LeRobot imports).

Time convention. LeRobot (like openpi) integrates the flow ODE from t = 1 (noise) to t = 0 (action)
with ``dt = -1 / num_steps`` and ``x <- x + dt * v``. The paper writes the same ODE the other way
round (x_0 noise, x_1 action). Mapping: the paper's ``x_0`` (the initial condition) is LeRobot's
``x_{t=1}``; the paper's "first K flow steps" ``x_{kΔt}, k = 1..K`` are the first K Euler steps
LeRobot takes, i.e. those starting at t = 1, 1 - 1/N, ..., 1 - (K-1)/N.

Shapes. ``noise`` is ``(B, chunk, D)`` where ``D`` is the model's padded action width
(``max_action_dim``); the user action ``u`` is already in the policy's *normalised* action space,
either ``(B, A)`` (one action, held over the first ``tau`` steps) or ``(B, T, A)`` with ``A <= D``.
Only entries ``[:, :tau, dims]`` are touched; padding dims always keep their noise.

Diagnostics (computed over the steered entries ``M = [:tau, dims]`` only):

* displacement ``D = sum_k ||v_k[M]||_2 * |dt|`` — the Euler estimate of the paper's
  ``∫ ||v_t(x_t)|| dt`` (its Appendix A), an upper bound on ``||x_final[M] - x_init[M]||``;
* alignment ``cos(x_final[M], x_init[M])`` — cosine similarity between the generated chunk and
  the injected initial condition on the steered entries (the quantity of the paper's Fig. 4d);
  1 means the flow kept the user's direction, 0 means it ignored it;
* ``ic_distance = ||x_final[M] - x_init[M]||_2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from lerobot_flowcontrol.baselines import BASELINE_MODES

#: "set" / "add" are flow control; the others are the rival methods in ``baselines.py``.
STEER_MODES = ("set", "add") + BASELINE_MODES

#: Arm joints of a Franka Panda; the gripper (dim 7 of the DROID action) is not steered by default.
DEFAULT_ARM_DIMS: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6)


@dataclass
class SteeringConfig:
    """How a user action becomes the flow's initial condition.

    Attributes:
        mode: ``"set"`` replaces the noise on the steered entries with ``scale * u``;
            ``"add"`` adds ``scale * u`` to the noise.
        tau: number of leading chunk steps that are steered (0 disables steering).
        dims: action dims to steer; empty means :data:`DEFAULT_ARM_DIMS` clipped to the action width.
        scale: multiplier on the (normalised) user action before it enters the noise.
        perturb_steps: ``K``, the number of leading Euler steps that are also pushed toward the
            user action (the paper's "change of mind", Appendix C). 0 = initial condition only.
        perturb_scale: multiplier on the per-step push ``u * sqrt(|dt|)``.
        on_invalid: what to do with a NaN/inf user action: ``"raise"`` or ``"ignore"`` (warn and
            run unsteered).
        gamma: noise level for ``mode="partial"`` (a point of the Euler grid, e.g. 0.5 for 10 steps).
    """

    mode: str = "set"
    tau: int = 8
    dims: list[int] = field(default_factory=list)
    scale: float = 1.0
    perturb_steps: int = 0
    perturb_scale: float = 1.0
    on_invalid: str = "raise"
    gamma: float = 0.5

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        if self.mode not in STEER_MODES:
            raise ValueError(f"steering mode must be one of {STEER_MODES}, got {self.mode!r}")
        if self.tau < 0:
            raise ValueError(f"steering tau must be >= 0 (number of chunk steps), got {self.tau}")
        if self.perturb_steps < 0:
            raise ValueError(f"steering perturb_steps (K) must be >= 0, got {self.perturb_steps}")
        if self.on_invalid not in ("raise", "ignore"):
            raise ValueError(f"steering on_invalid must be 'raise' or 'ignore', got {self.on_invalid!r}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"steering gamma (partial noising level) must be in [0, 1], got {self.gamma}")
        if any(d < 0 for d in self.dims):
            raise ValueError(f"steering dims must be non-negative action indices, got {self.dims}")


def resolve_dims(cfg: SteeringConfig, action_dim: int) -> list[int]:
    """Action dims that are steered, checked against the real action width ``action_dim``."""
    dims = list(cfg.dims) if cfg.dims else [d for d in DEFAULT_ARM_DIMS if d < action_dim]
    bad = [d for d in dims if d >= action_dim]
    if bad:
        raise ValueError(
            f"steering dims {bad} are outside the action (width {action_dim}); "
            f"choose dims in 0..{action_dim - 1}"
        )
    return dims


def steer_mask(shape: tuple[int, int, int], tau: int, dims: list[int], device=None) -> Tensor:
    """Boolean mask of shape ``(1, chunk, D)`` that is True on the steered entries ``[:tau, dims]``."""
    _, chunk, width = shape
    mask = torch.zeros(1, chunk, width, dtype=torch.bool, device=device)
    if tau > 0 and dims:
        mask[:, : min(tau, chunk), dims] = True
    return mask


def expand_user_action(u: Tensor, shape: tuple[int, int, int]) -> Tensor:
    """Broadcast a user action ``(B, A)`` or ``(B, T, A)`` to the noise shape ``(B, chunk, D)``.

    Steps beyond ``T`` repeat the last given step; dims beyond ``A`` are zero (they are never in
    the mask because :func:`resolve_dims` keeps dims below ``A``).
    """
    batch, chunk, width = shape
    if u.dim() == 2:
        u = u[:, None, :]
    if u.dim() != 3:
        raise ValueError(f"user action must be (B, A) or (B, T, A), got shape {tuple(u.shape)}")
    if u.shape[0] not in (1, batch):
        raise ValueError(f"user action batch {u.shape[0]} does not match the noise batch {batch}")
    if u.shape[-1] > width:
        raise ValueError(f"user action has {u.shape[-1]} dims but the model's action width is {width}")
    steps = u.shape[1]
    out = torch.zeros(u.shape[0], chunk, width, dtype=u.dtype, device=u.device)
    if steps == 1:  # one held action (the keyboard): a broadcast copy, no concatenation
        out[..., : u.shape[-1]] = u
    else:
        if steps < chunk:
            u = torch.cat([u, u[:, -1:].expand(-1, chunk - steps, -1)], dim=1)
        out[..., : u.shape[-1]] = u[:, :chunk]
    return out.expand(batch, -1, -1)


def initial_condition(noise: Tensor, u_full: Tensor, mask: Tensor, cfg: SteeringConfig) -> Tensor:
    """The steered initial condition (LeRobot's ``x_{t=1}``): noise with the user action written in.

    ``u_full`` has the noise's shape (see :func:`expand_user_action`); entries outside ``mask``
    are exactly the noise.
    """
    u_full = u_full.to(dtype=noise.dtype, device=noise.device)
    target = cfg.scale * u_full if cfg.mode == "set" else noise + cfg.scale * u_full
    return torch.where(mask, target, noise)


@dataclass
class SteeringDiagnostics:
    """Per-sample diagnostics of one steered chunk, each of shape ``(B,)``."""

    displacement: Tensor
    alignment: Tensor
    ic_distance: Tensor


class SteeredVelocity:
    """Per-step hook for an unchanged Euler loop: the K-step perturbation and the diagnostics.

    Call :meth:`apply` on the model's velocity at every Euler step (in loop order) and use the
    returned velocity. The paper's per-step perturbation ``x_k <- x_{k-1} + delta * sqrt(|dt|)``
    (``delta`` = the scaled user action on the steered entries; the paper's ``-sigma / sqrt(1/dt)``)
    is added to the Euler update of the first ``K`` steps. The loop computes ``x <- x + dt * v``,
    so it enters through the velocity as ``v + delta * sqrt(|dt|) / dt``; the loop itself is not
    touched, so any model that uses LeRobot's Euler loop gets it. The displacement is accumulated
    from the *model's* velocity, before the perturbation.
    """

    def __init__(self, u_full: Tensor, mask: Tensor, cfg: SteeringConfig, num_steps: int) -> None:
        self.mask = mask
        self.cfg = cfg
        self.dt = -1.0 / num_steps
        self.step = 0
        # The model's velocities, kept by reference: the displacement is computed from them only
        # when a diagnostic is read, so a control loop that never reads one pays nothing per step.
        self._velocities: list[Tensor] = []
        self._push = None
        if cfg.perturb_steps > 0:
            mask_f = mask.to(dtype=u_full.dtype, device=u_full.device)
            self._push = cfg.perturb_scale * cfg.scale * u_full * mask_f * (math.sqrt(abs(self.dt)) / self.dt)

    def apply(self, v: Tensor) -> Tensor:
        self._velocities.append(v)
        if self.step < self.cfg.perturb_steps:
            v = v + self._push
        self.step += 1
        return v

    @property
    def displacement(self) -> Tensor | None:
        if not self._velocities:
            return None
        mask_f = self.mask.to(dtype=self._velocities[0].dtype, device=self._velocities[0].device)
        norms = [torch.linalg.vector_norm((v * mask_f).flatten(1), dim=1) for v in self._velocities]
        return torch.stack(norms).sum(0) * abs(self.dt)

    def diagnostics(self, x_init: Tensor, x_final: Tensor, mask: Tensor | None = None) -> SteeringDiagnostics:
        """``x_init`` / ``x_final`` may be sliced to the real action dims; pass the sliced mask."""
        m = (self.mask if mask is None else mask).to(x_final.device)
        a = (x_final * m).flatten(1).float()
        b = (x_init * m).flatten(1).float()
        displacement = self.displacement
        return SteeringDiagnostics(
            displacement=displacement if displacement is not None else torch.zeros(a.shape[0], device=a.device),
            alignment=torch.nn.functional.cosine_similarity(a, b, dim=1, eps=1e-8),
            ic_distance=torch.linalg.vector_norm(a - b, dim=1),
        )


def check_user_action(u: Tensor, action_dim: int, cfg: SteeringConfig) -> Tensor | None:
    """Validate a raw user action; return it, or None when it must be ignored (``on_invalid``)."""
    if u.shape[-1] != action_dim:
        raise ValueError(
            f"steering input has {u.shape[-1]} dims but the policy's action has {action_dim}; "
            "give one value per action dim in the robot's units"
        )
    if not bool(torch.isfinite(u).all()):
        if cfg.on_invalid == "ignore":
            import warnings

            warnings.warn("steering input has NaN/inf entries; ignored, chunk sampled unsteered", stacklevel=3)
            return None
        raise ValueError(
            "steering input has NaN or infinite entries; fix the source, or set "
            "steering.on_invalid='ignore' to run unsteered instead"
        )
    return u
