"""Real-Time Chunking with flow control in the closed-loop harness, at a fixed inference delay.

``lerobot-rollout --inference.type=rtc`` runs inference in a thread, so its delay depends on wall
time; here the delay is a number of control steps, the same for every chunk, so RTC on and off
compare on the same seeds. The schedule, as RTC's: a chunk is requested when ``delay`` actions of
the current one are left; those run while it is computed (RTC's ``prev_chunk_left_over`` is the
current chunk's unexecuted rest), then the new chunk's actions from step ``delay`` on, for
``execute`` steps. With RTC off the schedule is the same and the chunk gets no guidance.

The policy observes every tick (``smallflow_fc``'s :meth:`history_batch` keeps its observation
history on this path). A key press is the paper's user path: the key's IK action held as the
steering input while the key is down.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from lerobot_flowcontrol.teleop import KeyboardSteering, KeyState

from .rollouts import observation_batch


@dataclass
class RTCEpisode:
    seed: int
    success: bool
    reached: str
    placed: str
    jumps: list = field(default_factory=list)  # |a_t - a_t-1| (raw units, arm joints) where chunks switch


def run_rtc_episode(
    policy,
    pre,
    post,
    env,
    seed: int,
    *,
    rtc: bool,
    delay: int = 2,
    execute: int | None = None,
    key: str | None = None,
    press_s: float = 1.0,
) -> RTCEpisode:
    """One episode with chunks scheduled as RTC schedules them; ``rtc`` turns the guidance on."""
    from lerobot.policies.rtc.configuration_rtc import RTCConfig

    execute = execute or policy.config.n_action_steps
    policy.config.rtc_config = RTCConfig(enabled=True, execution_horizon=execute) if rtc else None
    policy.init_rtc_processor()
    emb = env.embodiment
    steering = KeyboardSteering(emb)
    obs, info = env.reset(seed=seed)
    policy.reset()
    policy.clear_steering()
    torch.manual_seed(seed)
    queue: list[tuple[torch.Tensor, bool]] = []  # (normalised action, first of a new chunk?)
    last_raw = None
    jumps: list[float] = []
    steps = 0
    terminated = truncated = False
    try:
        while not (terminated or truncated):
            batch = pre(observation_batch(obs, env))
            policy.observe(batch)
            if len(queue) <= delay:
                held = frozenset({key}) if key and steps < press_s * emb.control_hz else frozenset()
                inp = steering.user_action(env.q, env.gripper, KeyState(held), policy.config.steering.tau)
                if inp is None:
                    policy.clear_steering()
                else:
                    policy.set_steering(torch.from_numpy(inp.action), dims=inp.dims, signature=inp.signature)
                left = torch.stack([a for a, _ in queue], dim=1) if (rtc and queue) else None
                with torch.no_grad():
                    chunk = policy.predict_action_chunk(
                        policy.history_batch(batch), inference_delay=delay, prev_chunk_left_over=left
                    )
                # The current chunk's rest runs while the new one is computed: the new one's
                # actions start at its step `delay` (at once for the first chunk of an episode).
                first = delay if queue else 0
                fresh = [(chunk[:, i], i == first and bool(queue)) for i in range(first, first + execute)]
                queue = queue + fresh
            a_norm, switches = queue.pop(0)
            raw = post(a_norm).squeeze(0).numpy()
            if switches and last_raw is not None:
                jumps.append(float(np.abs(raw[: emb.n_joints] - last_raw[: emb.n_joints]).max()))
            last_raw = raw
            obs, _, terminated, truncated, info = env.step(raw)
            steps += 1
    finally:
        policy.config.rtc_config = None
        policy.init_rtc_processor()
        policy.clear_steering()
    return RTCEpisode(seed, bool(info["is_success"]), info.get("reached", ""), info.get("placed", ""), jumps)
