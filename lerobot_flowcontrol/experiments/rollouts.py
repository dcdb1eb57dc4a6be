"""Closed-loop rollouts of a steerable policy in the sim, with scripted operators.

Every condition runs the same env seeds and the same torch seeds, so conditions are paired.
Reported per episode: ``reached`` (which object the gripper first went down to), ``picked``
(objects lifted > 3 cm), ``placed``, ``success`` and time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from lerobot_flowcontrol.keyboard.command import KeyboardSteering, KeyboardSteeringConfig
from lerobot_flowcontrol.keyboard.keys import KeyState
from lerobot_flowcontrol.sim.env import CONTROL_HZ, FlowControlPandaEnv

Operator = Callable[[FlowControlPandaEnv, int], KeyState]


def press_left_until_near_left_block(margin: float = 0.05) -> Operator:
    """The paper's user path on two_block: hold "left" until the TCP is within ``margin`` of the
    left block in y, then let go for the rest of the episode."""
    state = {"released": False}

    def op(env: FlowControlPandaEnv, step: int) -> KeyState:
        if step == 0:
            state["released"] = False
        if state["released"]:
            return KeyState()
        if env.tcp_pos[1] >= env.object_pose("block_left")[0][1] - margin:
            state["released"] = True
            return KeyState()
        return KeyState(frozenset({"left"}))

    return op


def load_policy(path: str, device: str = "cpu"):
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    cfg = PreTrainedConfig.from_pretrained(path)
    cfg.device = device
    policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg).eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=path,
                                         preprocessor_overrides={"device_processor": {"device": device}})
    return policy, pre, post


@dataclass
class EpisodeResult:
    seed: int
    success: bool
    reached: str
    picked: list
    placed: str
    seconds: float
    steered_steps: int


def run_episode(policy, pre, post, env: FlowControlPandaEnv, seed: int, operator: Operator | None = None,
                steering: KeyboardSteering | None = None) -> EpisodeResult:
    obs, info = env.reset(seed=seed)
    policy.reset()
    torch.manual_seed(seed)
    steering = steering or KeyboardSteering(KeyboardSteeringConfig())
    picked: set[str] = set()
    steered = steps = 0
    tau = max(1, policy.config.steering.tau)
    while True:
        batch = {"observation.state": torch.from_numpy(obs["agent_pos"])[None],
                 "observation.environment_state": torch.from_numpy(obs["environment_state"])[None],
                 "task": [env.task_description]}
        if operator is not None:
            keys = operator(env, steps)
            inp = steering.user_action(env.q, env.gripper, keys, tau)
            if inp is None:
                policy.clear_steering()
            else:
                policy.set_steering(torch.from_numpy(inp.action), dims=inp.dims, signature=inp.signature)
                steered += 1
        with torch.no_grad():
            action = post(policy.select_action(pre(batch)))
        obs, _, terminated, truncated, info = env.step(action.squeeze(0).numpy())
        steps += 1
        for name, (p, _) in env.objects().items():
            if p[2] > 0.04:
                picked.add(name)
        if terminated or truncated:
            break
    return EpisodeResult(seed, bool(info["is_success"]), info.get("reached", ""), sorted(picked), info.get("placed", ""),
                         steps / CONTROL_HZ, steered)


def summarize(results: list[EpisodeResult], objects=("block_left", "block_right")) -> dict:
    n = len(results)
    out = {"episodes": n, "success": sum(r.success for r in results)}
    for o in objects:
        short = o.removeprefix("block_")
        out[f"reached_{short}"] = sum(r.reached == o for r in results)
        out[f"picked_{short}"] = sum(o in r.picked for r in results)
        out[f"placed_{short}"] = sum(r.placed == short for r in results)
    out["mean_seconds"] = float(np.mean([r.seconds for r in results])) if results else 0.0
    return out
