"""The per-step side of flow control: the K-step push toward the input, and the diagnostics.

Diagnostics (computed over the steered entries ``M = [:tau, dims]`` only):

* displacement ``D = sum_k ||v_k[M]||_2 * |dt|``: the Euler estimate of the paper's
  ``∫ ||v_t(x_t)|| dt`` (its Appendix A), an upper bound on ``||x_final[M] - x_init[M]||``;
* alignment ``cos(x_final[M], x_init[M])``: cosine similarity between the generated chunk and
  the injected initial condition on the steered entries (the quantity of the paper's Fig. 4d);
  1 means the flow kept the user's direction, 0 means it ignored it;
* ``ic_distance = ||x_final[M] - x_init[M]||_2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from .config import SteeringConfig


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
        # Detached: under RTC the velocity carries an autograd graph, which must not outlive the step.
        self._velocities.append(v.detach())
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
            displacement=displacement
            if displacement is not None
            else torch.zeros(a.shape[0], device=a.device),
            alignment=torch.nn.functional.cosine_similarity(a, b, dim=1, eps=1e-8),
            ic_distance=torch.linalg.vector_norm(a - b, dim=1),
        )
