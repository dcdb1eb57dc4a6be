"""Flow control and LeRobot's Real-Time Chunking (RTC) on the same chunk.

RTC guides the first steps of each new chunk toward the previous chunk's leftover actions (the
actions that run while the new chunk is being computed), and flow control writes the person's
intent into the same first steps. Left alone, RTC wins: the steered entries are pulled back to
the previous chunk, which was made before the key was pressed. The composition:

- with no steering input, RTC acts exactly as LeRobot's (this processor adds nothing);
- while an input is held, the intent is written from the inference delay ``d`` on (entries
  ``d .. d + tau``: the first ``d`` actions of the new chunk run as the old chunk's anyway), and on
  the steered entries RTC's guidance is removed: their velocity is the model's own, so the flow
  carries the person's initial condition, while every other entry is guided as RTC guides it.

LeRobot's ``RTCProcessor`` weights its guidance per step only (the same for every action dim), so
the per-entry part is this subclass: it keeps LeRobot's guidance and puts the model's unguided
velocity back on the masked entries.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from lerobot.policies.rtc.modeling_rtc import RTCProcessor
from torch import Tensor


class SteeredRTCProcessor(RTCProcessor):
    """LeRobot's RTC guidance, except on the entries of :attr:`unguided` (a ``(B, T, A)`` bool mask)."""

    def __init__(self, rtc_config) -> None:
        super().__init__(rtc_config)
        self.unguided: Tensor | None = None

    @contextlib.contextmanager
    def without_guidance_on(self, mask: Tensor | None) -> Iterator[None]:
        """Within the block, ``mask``'s entries follow the model's own velocity."""
        outer, self.unguided = self.unguided, mask
        try:
            yield
        finally:
            self.unguided = outer

    def denoise_step(
        self,
        x_t,
        prev_chunk_left_over,
        inference_delay,
        time,
        original_denoise_step_partial,
        execution_horizon=None,
    ) -> Tensor:
        mask = self.unguided
        if mask is None or prev_chunk_left_over is None:
            return super().denoise_step(
                x_t,
                prev_chunk_left_over,
                inference_delay,
                time,
                original_denoise_step_partial,
                execution_horizon,
            )
        seen: dict[str, Tensor] = {}

        def remember(x: Tensor) -> Tensor:
            v = original_denoise_step_partial(x)
            seen["v"] = v.detach()
            return v

        guided = super().denoise_step(
            x_t, prev_chunk_left_over, inference_delay, time, remember, execution_horizon
        )
        return torch.where(mask.to(guided.device), seen["v"].to(guided.dtype), guided)


def steered_rtc_processor(policy) -> SteeredRTCProcessor | None:
    """The policy's RTC processor when it composes with steering (RTC on and made by the mixin)."""
    rtc = getattr(policy, "rtc_processor", None)
    enabled = getattr(getattr(policy, "config", None), "rtc_config", None)
    if isinstance(rtc, SteeredRTCProcessor) and enabled is not None and enabled.enabled:
        return rtc
    return None
