#!/usr/bin/env python
"""Key-to-action latency: the policy in the robot's process vs through LeRobot's async inference.

Both run the shipped two_block policy on the simulated Panda in real time, with the same scripted
key presses (left, release, right, release, ...). Latency is measured per key change, from the tick
the keys are read to the first executed action whose chunk was sampled for them:

- local: ``select_action`` re-plans in the tick the keys changed (as ``lerobot-rollout
  --inference.type=sync`` and the keyboard teleop do);
- async: the ``lerobot-flowcontrol policy-server`` in another process on loopback, this process
  the ``robot-client``; the change travels with the next observation.

MUJOCO_GL=egl python scripts/bench_async_latency.py [--seconds 30] [--port 18765]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


def _schedule(seconds: float) -> str:
    keys, items, t = ("left_arrow", "right_arrow"), [], 0.5
    while t + 1.0 < seconds:
        items.append(f"{keys[len(items) % 2]}@{t:.2f}-{t + 1.0:.2f}")
        t += 2.0
    return "scripted:" + ",".join(items)


def local(policy_path: str, keys: str, seconds: float) -> list[float]:
    from lerobot_flowcontrol.experiments.rollouts import load_policy, observation_batch
    from lerobot_flowcontrol.robots import FlowControlPandaSimConfig
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim
    from lerobot_flowcontrol.teleop import KeyboardPolicySource

    policy, pre, post = load_policy(policy_path)
    robot = FlowControlPandaSim(FlowControlPandaSimConfig(task="two_block", camera_names=[]))
    robot.connect()
    emb = robot.embodiment
    src = KeyboardPolicySource.build(
        emb, keys, keymap="arrows", speed=None, action_space=None, horizon=policy.config.steering.tau
    )
    policy.steering_source = src
    policy.reset()
    out, held = [], frozenset()
    dt = 1.0 / emb.control_hz
    try:
        for _ in range(int(seconds * emb.control_hz)):
            start = time.perf_counter()
            robot.get_observation()  # publishes the tick the key source reads
            batch = observation_batch(robot._obs, robot.env)
            t0 = time.perf_counter()
            action = post(policy.select_action(pre(batch)))[0].numpy()
            robot.send_action(dict(zip(robot.action_features, action.astype(float), strict=True)))
            if src.last_keys.held != held:
                held = src.last_keys.held
                out.append(time.perf_counter() - t0)
            time.sleep(max(0.0, dt - (time.perf_counter() - start)))
    finally:
        robot.disconnect()
    return out


def remote(policy_path: str, keys: str, seconds: float, port: int) -> list[float]:
    from lerobot_flowcontrol.async_inference import allow_plugin_policies
    from lerobot_flowcontrol.async_inference.robot_client import FlowControlRobotClientConfig, run_client
    from lerobot_flowcontrol.robots import FlowControlPandaSimConfig

    exe = Path(sys.executable).parent / "lerobot-flowcontrol"
    server = subprocess.Popen(
        [str(exe), "policy-server", "--host=127.0.0.1", f"--port={port}", "--fps=15"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        for line in server.stdout:
            if "listening on" in line:
                break
        else:
            raise SystemExit("the policy server did not start")
        allow_plugin_policies()
        cfg = FlowControlRobotClientConfig(
            policy_type="smallflow_fc",
            pretrained_name_or_path=policy_path,
            robot=FlowControlPandaSimConfig(task="two_block", camera_names=[]),
            actions_per_chunk=8,
            server_address=f"127.0.0.1:{port}",
            fps=15,
            task="put the block in the hole",
            key_source=keys,
            duration_s=seconds,
        )
        return run_client(cfg).latency
    finally:
        server.terminate()
        server.wait(timeout=10)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=30.0, help="run length of each path (default: 30)")
    p.add_argument("--port", type=int, default=18765, help="loopback port of the policy server")
    a = p.parse_args()

    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.plugin import register

    register()
    path = str(checkpoint_path("two_block"))
    keys = _schedule(a.seconds)
    rows = {
        "local (sync)": local(path, keys, a.seconds),
        "async, loopback": remote(path, keys, a.seconds, a.port),
    }
    print(f"\nkey-to-action latency, two_block policy, simulated Panda at 15 fps, keys {keys}")
    print(f"{'path':<18} {'changes':>7} {'mean ms':>8} {'p95 ms':>8}")
    for name, lat in rows.items():
        ms = np.asarray(lat) * 1000
        print(f"{name:<18} {ms.size:>7} {ms.mean():>8.1f} {np.percentile(ms, 95):>8.1f}")


if __name__ == "__main__":
    main()
