"""Real-Time Chunking with flow control in the closed-loop harness, at a fixed inference delay.

``lerobot-rollout --inference.type=rtc`` runs inference in a thread, so its delay depends on wall
time; here the delay is a number of control steps, the same for every chunk, so RTC on and off
compare on the same seeds. The schedule, as RTC's: a chunk is requested when ``delay`` actions of
the current one's window are left; those run while it is computed, then the new chunk's actions
from step ``delay`` on, for ``execute`` steps. RTC's ``prev_chunk_left_over`` is everything of the
current chunk not yet executed (the window's rest and the chunk beyond it), guided over the first
``horizon`` steps. With RTC off the schedule is the same (the intent also starts at ``delay``)
and the chunk gets no guidance.

The policy observes every tick (``smallflow_fc``'s :meth:`history_batch` keeps its observation
history on this path). A key press is the paper's user path: the key's IK action held as the
steering input while the key is down.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from lerobot_flowcontrol.teleop import KeyboardSteering, KeyboardSteeringConfig, KeyState

from .rollouts import observation_batch, steer_with_keys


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
    horizon: int = 8,
    max_guidance_weight: float = 10.0,
    key: str | None = None,
    press_s: float = 1.0,
) -> RTCEpisode:
    """One episode with chunks scheduled as RTC schedules them; ``rtc`` turns the guidance on."""
    from lerobot.policies.rtc.configuration_rtc import RTCConfig

    execute = execute or policy.config.n_action_steps
    before = getattr(policy.config, "rtc_config", None)
    policy.config.rtc_config = (
        RTCConfig(enabled=True, execution_horizon=horizon, max_guidance_weight=max_guidance_weight)
        if rtc
        else None
    )
    policy.init_rtc_processor()
    emb = env.embodiment
    steering = KeyboardSteering(
        emb,
        KeyboardSteeringConfig(
            action_space=policy.action_layout.space, escalation=policy.config.steering.escalation
        ),
    )
    obs, info = env.reset(seed=seed)
    policy.reset()
    policy.clear_steering()
    torch.manual_seed(seed)
    queue: list[tuple[torch.Tensor, bool]] = []  # (normalised action, first of a new chunk?)
    beyond: list[torch.Tensor] = []  # the current chunk after its executed window
    last_raw = None
    jumps: list[float] = []
    steps = 0
    last_read: int | None = None
    terminated = truncated = False
    try:
        while not (terminated or truncated):
            batch = pre(observation_batch(obs, env))
            policy.observe(batch)
            if len(queue) <= delay:
                held = frozenset({key}) if key and steps < press_s * emb.control_hz else frozenset()
                # Read once per chunk: the escalation's clock advances by the ticks since the last read.
                ticks = steps - last_read if last_read is not None else 1
                last_read = steps
                steer_with_keys(policy, steering, env, KeyState(held), policy.config.steering.tau, ticks)
                rest = [a for a, _ in queue] + beyond
                left = torch.stack(rest, dim=1) if (rtc and rest) else None
                with torch.no_grad():
                    chunk = policy.predict_action_chunk(
                        policy.history_batch(batch),
                        inference_delay=delay if queue else 0,
                        prev_chunk_left_over=left,
                        execution_horizon=horizon,
                    )
                # The current chunk's window runs out while the new one is computed: the new one's
                # actions start at its step `delay` (at once for the first chunk of an episode).
                first = delay if queue else 0
                fresh = [(chunk[:, i], i == first and bool(queue)) for i in range(first, first + execute)]
                beyond = [chunk[:, i] for i in range(first + execute, chunk.shape[1])]
                queue = queue + fresh
            a_norm, switches = queue.pop(0)
            raw = post(a_norm).squeeze(0).numpy()
            if switches and last_raw is not None:
                jumps.append(float(np.abs(raw[: emb.n_joints] - last_raw[: emb.n_joints]).max()))
            last_raw = raw
            obs, _, terminated, truncated, info = env.step(raw)
            steps += 1
    finally:
        policy.config.rtc_config = before
        policy.init_rtc_processor()
        policy.clear_steering()
    return RTCEpisode(seed, bool(info["is_success"]), info.get("reached", ""), info.get("placed", ""), jumps)


def chunk_time_ratio(
    policy,
    pre,
    env,
    *,
    delay: int = 2,
    horizon: int = 8,
    max_guidance_weight: float = 10.0,
    repeats: int = 50,
) -> dict:
    """What RTC's guidance costs per chunk: ``predict_action_chunk`` with RTC (the previous chunk's
    rest given, as in :func:`run_rtc_episode`) against without, calls interleaved on one model and
    one observation (seed 0's start), medians and their ratio."""
    import time

    from lerobot.policies.rtc.configuration_rtc import RTCConfig

    obs, _ = env.reset(seed=0)
    policy.reset()
    batch = pre(observation_batch(obs, env))
    policy.observe(batch)
    hist = policy.history_batch(batch)
    before = getattr(policy.config, "rtc_config", None)
    times: dict[bool, list[float]] = {False: [], True: []}
    try:
        with torch.no_grad():
            rest = policy.predict_action_chunk(hist)[:, policy.config.n_action_steps - delay :]
        for i in range(2 * repeats + 4):
            rtc = bool(i % 2)
            policy.config.rtc_config = (
                RTCConfig(enabled=True, execution_horizon=horizon, max_guidance_weight=max_guidance_weight)
                if rtc
                else None
            )
            policy.init_rtc_processor()
            t = time.perf_counter()
            with torch.no_grad():
                policy.predict_action_chunk(
                    hist,
                    inference_delay=delay,
                    prev_chunk_left_over=rest if rtc else None,
                    execution_horizon=horizon,
                )
            if i >= 4:  # the first calls warm up
                times[rtc].append(time.perf_counter() - t)
    finally:
        policy.config.rtc_config = before
        policy.init_rtc_processor()
    off, on = (1e3 * float(np.median(times[k])) for k in (False, True))
    return {"off_ms": off, "on_ms": on, "ratio": on / off, "repeats": repeats}
