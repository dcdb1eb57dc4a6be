"""Simulation benchmarks: env step rate with and without cameras, and scripted-expert success.

Printed figures, not pass/fail tests. Run ``python scripts/bench_sim.py --help``.
"""

from __future__ import annotations

import os
import time

import numpy as np

from lerobot_flowcontrol.sim.experts import run_expert_episode
from lerobot_flowcontrol.sim.mujoco_gl import mujoco
from lerobot_flowcontrol.sim.robots import sim_robot


def _warm_up(env) -> np.ndarray:
    if env.action_mode == "joint_velocity":
        return np.zeros(env.embodiment.action_dim)
    return np.r_[env.q_cmd, 40.0]


def _hold_still(env, rng) -> np.ndarray:
    """A plausible action: small joint velocities (Panda) or small moves around the targets (SO-101)."""
    n = env.embodiment.n_joints
    if env.action_mode == "joint_velocity":
        return np.r_[rng.uniform(-0.2, 0.2, n), 0.0]
    return np.r_[env.q_cmd + rng.uniform(-1.0, 1.0, n), 40.0]


def step_rates(
    task: str = "two_block", image_size: int = 224, steps: int = 150, seed: int = 0, robot: str = "panda"
) -> dict:
    """Control steps per second (and real-time factors) for physics only, env without and with cameras."""
    sim = sim_robot(robot)
    out = {}
    env = sim.make_env(task, obs_images=False)
    hz = env.control_hz
    env.reset(seed=seed)
    substeps = round(1.0 / (hz * env.model.opt.timestep))
    t = time.perf_counter()
    for _ in range(steps * substeps):
        mujoco.mj_step(env.model, env.data)
    dt = (time.perf_counter() - t) / steps
    out["physics_only"] = {"ms_per_control_step": 1e3 * dt, "x_realtime": (1 / hz) / dt}
    rng = np.random.default_rng(seed)
    for label, images in (("env_no_cameras", False), (f"env_2_cameras_{image_size}px", True)):
        env = sim.make_env(task, obs_images=images, image_size=image_size)
        env.reset(seed=seed)
        env.step(_warm_up(env))  # renderer warm-up
        t = time.perf_counter()
        for _ in range(steps):
            env.step(_hold_still(env, rng))
        dt = (time.perf_counter() - t) / steps
        out[label] = {"ms_per_control_step": 1e3 * dt, "x_realtime": (1 / hz) / dt}
        env.close()
    out["substeps"] = substeps
    return out


def expert_success(
    task: str, episodes: int, seed: int = 1000, gap_cm: int = 4, robot: str = "panda", **expert_kwargs
) -> dict:
    sim = sim_robot(robot)
    env = sim.make_env(task, obs_images=False, gap_cm=gap_cm)
    cfg = sim.expert_config_class(**expert_kwargs)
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
        "mean_seconds": float(np.mean(steps)) / env.control_hz,
        "wall_s_per_episode": (time.perf_counter() - t) / episodes,
    }


def main(episodes: int = 40, image_size: int = 224, robots=("panda", "so101")) -> None:
    print(f"threads: LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'unset')} (1 = one core for rendering)")
    for robot in robots:
        sim = sim_robot(robot)
        rates = step_rates(image_size=image_size, robot=robot)
        hz = sim.env_class.control_hz
        print(f"\n{robot}: step rate (two_block, {hz} Hz control, {rates.pop('substeps')} physics substeps):")
        for k, v in rates.items():
            print(f"  {k:<24} {v['ms_per_control_step']:7.2f} ms/step   {v['x_realtime']:7.1f}x real time")
        print(
            f"{robot}: scripted experts ({episodes} episodes each, seeds 1000+; marker_bowl with "
            "wrong_marker_prob=0 and two_block with its default 15% left):"
        )
        for task in sim.task_names:
            kw = {"wrong_marker_prob": 0.0} if task == "marker_bowl" else {}
            r = expert_success(task, episodes, robot=robot, **kw)
            print(
                f"  {task:<12} success {r['success']:>3}/{r['episodes']} = {100 * r['rate']:5.1f}%   "
                f"mean episode {r['mean_seconds']:5.1f} s   wall {r['wall_s_per_episode']:.2f} s/ep"
            )
        if robot == "panda":
            r = expert_success("five_block", episodes, gap_cm=0)
            print(
                f"  {'five_block 0cm':<12} success {r['success']:>3}/{r['episodes']} = {100 * r['rate']:5.1f}%"
            )
