"""Simulation benchmarks: env step rate with and without cameras, and scripted-expert success.

Printed figures, not pass/fail tests. Run ``python scripts/bench_sim.py --help``.
"""

from __future__ import annotations

import os
import time

import numpy as np

from lerobot_flowcontrol.sim.env import CONTROL_HZ, SUBSTEPS, FlowControlPandaEnv
from lerobot_flowcontrol.sim.experts import ExpertConfig, run_expert_episode
from lerobot_flowcontrol.sim.mujoco_gl import mujoco
from lerobot_flowcontrol.sim.tasks import TASKS


def step_rates(task: str = "two_block", image_size: int = 224, steps: int = 150, seed: int = 0) -> dict:
    """Control steps per second (and real-time factors) for physics only, env without and with cameras."""
    out = {}
    env = FlowControlPandaEnv(task, obs_images=False)
    env.reset(seed=seed)
    t = time.perf_counter()
    for _ in range(steps * SUBSTEPS):
        mujoco.mj_step(env.model, env.data)
    dt = (time.perf_counter() - t) / steps
    out["physics_only"] = {"ms_per_control_step": 1e3 * dt, "x_realtime": (1 / CONTROL_HZ) / dt}
    rng = np.random.default_rng(seed)
    for label, images in (("env_no_cameras", False), (f"env_2_cameras_{image_size}px", True)):
        env = FlowControlPandaEnv(task, obs_images=images, image_size=image_size)
        env.reset(seed=seed)
        env.step(np.zeros(FlowControlPandaEnv.embodiment.action_dim))  # renderer warm-up
        t = time.perf_counter()
        for _ in range(steps):
            env.step(np.r_[rng.uniform(-0.2, 0.2, FlowControlPandaEnv.embodiment.n_joints), 0.0])
        dt = (time.perf_counter() - t) / steps
        out[label] = {"ms_per_control_step": 1e3 * dt, "x_realtime": (1 / CONTROL_HZ) / dt}
        env.close()
    return out


def expert_success(task: str, episodes: int, seed: int = 1000, gap_cm: int = 4, **expert_kwargs) -> dict:
    env = FlowControlPandaEnv(task, obs_images=False, gap_cm=gap_cm)
    cfg = ExpertConfig(**expert_kwargs)
    ok, steps, t = 0, [], time.perf_counter()
    for i in range(episodes):
        r = run_expert_episode(env, seed=seed + i, config=cfg)
        ok += r["success"]
        steps.append(r["steps"])
    return {
        "task": task,
        "episodes": episodes,
        "success": ok,
        "rate": ok / episodes,
        "mean_seconds": float(np.mean(steps)) / CONTROL_HZ,
        "wall_s_per_episode": (time.perf_counter() - t) / episodes,
    }


def main(episodes: int = 40, image_size: int = 224, tasks=TASKS) -> None:
    print(f"threads: LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'unset')} (1 = one core for rendering)")
    rates = step_rates(image_size=image_size)
    print(f"\nStep rate (two_block, {CONTROL_HZ} Hz control, {SUBSTEPS} physics substeps):")
    for k, v in rates.items():
        print(f"  {k:<24} {v['ms_per_control_step']:7.2f} ms/step   {v['x_realtime']:7.1f}x real time")
    print(
        f"\nScripted experts ({episodes} episodes each, seeds 1000+; marker_bowl with wrong_marker_prob=0 "
        "and two_block with its default 15% left):"
    )
    for task in tasks:
        kw = {"wrong_marker_prob": 0.0} if task == "marker_bowl" else {}
        r = expert_success(task, episodes, **kw)
        print(
            f"  {task:<12} success {r['success']:>3}/{r['episodes']} = {100 * r['rate']:5.1f}%   "
            f"mean episode {r['mean_seconds']:5.1f} s   wall {r['wall_s_per_episode']:.2f} s/ep"
        )
    r = expert_success("five_block", episodes, gap_cm=0)
    print(f"  {'five_block 0cm':<12} success {r['success']:>3}/{r['episodes']} = {100 * r['rate']:5.1f}%")
