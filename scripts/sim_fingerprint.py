#!/usr/bin/env python
"""The simulation's behaviour as hashes: each arm's scripted expert over fixed seeds and options
(its recorded actions, the observations they were chosen from, the verdicts) and the cameras'
first frames. A refactor of the sim that keeps these hashes keeps every demo, test count and
table made from them.

    python scripts/sim_fingerprint.py                 # prints one line per case, then the total
    python scripts/sim_fingerprint.py --json out.json

The same machine gives the same hashes; another CPU or MuJoCo build may differ in the last bits.
"""

from __future__ import annotations

import argparse
import hashlib
import json

import numpy as np

from lerobot_flowcontrol.sim.experts import run_expert_episode
from lerobot_flowcontrol.sim.robots import sim_robot

# (robot, task, env kwargs, expert config kwargs, episode kwargs, seeds)
CASES = [
    ("panda", "two_block", {}, {}, {}, (0, 1, 2)),
    (
        "panda",
        "two_block",
        {},
        {"careful_place": True, "careful_grasp": True},
        {"noise": 0.08, "push_prob": 1.0},
        (3, 4),
    ),
    ("panda", "two_block", {"action_mode": "ee_delta"}, {}, {"noise": 0.08, "push_prob": 1.0}, (5, 6)),
    ("panda", "five_block", {"gap_cm": 2}, {"approach_jitter": 0.01}, {"push_prob": 1.0}, (7,)),
    (
        "panda",
        "marker_bowl",
        {},
        {"careful_grasp": True, "retarget_phases": ("approach", "descend")},
        {"push_prob": 1.0},
        (8, 9),
    ),
    ("panda", "cup_stack", {}, {"cup_order": "index"}, {"noise": 0.05}, (10,)),
    ("so101", "two_block", {}, {}, {}, (0, 1, 2)),
    ("so101", "two_block", {}, {"careful_place": True}, {"noise": 0.08, "push_prob": 1.0}, (3, 4, 5)),
]


def episode_hash(robot: str, task: str, env_kw: dict, cfg_kw: dict, ep_kw: dict, seed: int) -> str:
    sim = sim_robot(robot)
    env = sim.make_env(task, obs_images=False, **env_kw)
    h = hashlib.sha256()

    def on_step(obs, action, info):
        h.update(np.asarray(action, dtype=np.float64).tobytes())
        h.update(np.asarray(obs["agent_pos"], dtype=np.float64).tobytes())
        h.update(np.asarray(obs["environment_state"], dtype=np.float64).tobytes())
        h.update(repr(sorted((k, v) for k, v in info.items() if isinstance(v, (bool, str, int)))).encode())

    result = run_expert_episode(env, seed, sim.expert_config_class(**cfg_kw), on_step=on_step, **ep_kw)
    h.update(
        repr((result["success"], result["steps"], sorted(result["choice"].items()), result["push"])).encode()
    )
    env.close()
    return h.hexdigest()[:16]


def frames_hash(robot: str, task: str) -> str:
    sim = sim_robot(robot)
    env = sim.make_env(task, image_size=32)
    obs, _ = env.reset(seed=0)
    h = hashlib.sha256()
    for cam in sorted(obs["pixels"]):
        h.update(obs["pixels"][cam].tobytes())
    env.close()
    return h.hexdigest()[:16]


def random_actions_hash(robot: str, action_mode: str, seed: int = 0, steps: int = 40) -> str:
    """The env alone: seeded random actions in ``action_mode`` from a reset, observations hashed."""
    sim = sim_robot(robot)
    env = sim.make_env("two_block", obs_images=False, action_mode=action_mode)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    h = hashlib.sha256()
    for _ in range(steps):
        obs, _, _, _, info = env.step(env.action_space.sample())
        h.update(np.asarray(obs["agent_pos"], dtype=np.float64).tobytes())
        h.update(np.asarray(obs["environment_state"], dtype=np.float64).tobytes())
        h.update(repr(info["reached"]).encode())
    env.close()
    return h.hexdigest()[:16]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", default=None)
    a = p.parse_args()
    out: dict[str, str] = {}
    for robot, task, env_kw, cfg_kw, ep_kw, seeds in CASES:
        for seed in seeds:
            key = f"{robot} {task} env={env_kw} expert={cfg_kw} episode={ep_kw} seed={seed}"
            out[key] = episode_hash(robot, task, env_kw, cfg_kw, ep_kw, seed)
            print(out[key], key, flush=True)
    for robot, task in (
        ("panda", "two_block"),
        ("panda", "marker_bowl"),
        ("panda", "cup_stack"),
        ("so101", "two_block"),
    ):
        key = f"{robot} {task} frames"
        out[key] = frames_hash(robot, task)
        print(out[key], key, flush=True)
    for robot, mode in (
        ("panda", "joint_velocity"),
        ("panda", "joint_position"),
        ("panda", "ee_delta"),
        ("so101", "joint_position"),
    ):
        key = f"{robot} random {mode} actions"
        out[key] = random_actions_hash(robot, mode)
        print(out[key], key, flush=True)
    total = hashlib.sha256("".join(out.values()).encode()).hexdigest()[:16]
    print("total", total)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"cases": out, "total": total}, f, indent=1)


if __name__ == "__main__":
    main()
