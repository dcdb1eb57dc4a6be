"""The rival methods as steering strategies (``steering.mode`` = partial | inversion | override).

Each samples the policy's own unsteered chunk from the same noise first (the reference), builds
the target chunk from it, and then runs its method through the policy's :class:`FlowSampler`.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import torch
from torch import Tensor

from lerobot_flowcontrol.core.config import SteeringConfig
from lerobot_flowcontrol.core.strategy import FlowSampler, SteeredChunk
from lerobot_flowcontrol.core.velocity import SteeredVelocity

from .targets import invert, override, partial_noising, partial_start, target_chunk


class _Baseline:
    def sample(
        self, sampler: FlowSampler, noise: Tensor, u_full: Tensor, mask: Tensor, cfg: SteeringConfig
    ) -> SteeredChunk:
        captured: dict = {}

        def capture(denoise_step, args, kwargs):  # the model's other inputs, for the inverse ODE
            captured["step"], captured["args"], captured["kwargs"] = denoise_step, args, kwargs
            return denoise_step(*args, **kwargs)

        reference = sampler.sample(noise.clone(), capture)
        a = reference.shape[-1]
        ref_full = noise.clone()
        ref_full[..., :a] = reference
        target = target_chunk(ref_full, u_full, mask, cfg.scale)
        actions = self.finish(sampler, noise, ref_full, target, u_full, mask, cfg, captured)[..., :a]
        # No per-step velocities: the displacement reads 0; alignment is to the target chunk.
        diag = SteeredVelocity(u_full, mask, replace(cfg, perturb_steps=0), sampler.num_steps)
        return SteeredChunk(
            actions, functools.partial(diag.diagnostics, target[..., :a], actions, mask[..., :a])
        )

    def finish(self, sampler, noise, ref_full, target, u_full, mask, cfg, captured) -> Tensor:
        raise NotImplementedError


class Override(_Baseline):
    """Execute the user action on the steered entries, the policy's sample elsewhere."""

    def finish(self, sampler, noise, ref_full, target, u_full, mask, cfg, captured) -> Tensor:
        return override(ref_full, u_full, mask, cfg.scale)


class PartialNoising(_Baseline):
    """SDEdit-style: noise the target to ``gamma`` and run only the Euler steps below it."""

    def finish(self, sampler, noise, ref_full, target, u_full, mask, cfg, captured) -> Tensor:
        skip = partial_start(cfg.gamma, sampler.num_steps)
        step = {"k": 0}

        def skipping(denoise_step, args, kwargs):  # steps above t = gamma are not taken (nor paid for)
            step["k"] += 1
            return torch.zeros_like(kwargs["x_t"]) if step["k"] <= skip else denoise_step(*args, **kwargs)

        return sampler.sample(partial_noising(noise, target, cfg.gamma), skipping)


class Inversion(_Baseline):
    """Integrate the target back to its noise with the model's own velocity, then sample forward."""

    def finish(self, sampler, noise, ref_full, target, u_full, mask, cfg, captured) -> Tensor:
        step, args, kw = captured["step"], captured["args"], captured["kwargs"]
        z = invert(lambda x, t: step(*args, **{**kw, "x_t": x, "timestep": t}), target, sampler.num_steps)
        return sampler.sample(z)


BASELINE_STRATEGIES = {"partial": PartialNoising(), "inversion": Inversion(), "override": Override()}
