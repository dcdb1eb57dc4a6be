#!/usr/bin/env python
"""Key-to-action latency: the policy in the robot's process vs through LeRobot's remote inference.

Both run the shipped small pi0.5 (``pi05_two_block``) on the simulated Panda in real time, with the
same scripted key presses (left, release, right, release, ...). Latency is measured per key change,
from the tick the keys are read to the first executed action whose chunk was sampled for them:

- local: ``select_action`` re-plans in the tick the keys changed (as ``lerobot-rollout
  --inference.type=sync`` and the keyboard teleop do);
- remote: ``lerobot-flowcontrol policy-server`` in another process, ``lerobot-rollout
  --inference.type=remote`` with the ``flowcontrol_tap`` robot and the keys in a third, over Zenoh
  on loopback; the tap measures it (its ``key-to-action latency`` line).

MUJOCO_GL=egl python scripts/bench_remote_latency.py [--seconds 30] [--port 17461]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
BIN = Path(sys.executable).parent
INNER = {
    "type": "flowcontrol_panda_sim",
    "task": "two_block",
    "image_size": 32,
    "camera_names": ["scene", "wrist"],
}


def _schedule(seconds: float) -> str:
    keys, items, t = ("left_arrow", "right_arrow"), [], 0.5
    while t + 1.0 < seconds:
        items.append(f"{keys[len(items) % 2]}@{t:.2f}-{t + 1.0:.2f}")
        t += 2.0
    return "scripted:" + ",".join(items)


def local(policy_path: str, keys: str, seconds: float) -> np.ndarray:
    from lerobot_flowcontrol.experiments.rollouts import load_policy, observation_batch
    from lerobot_flowcontrol.robots import FlowControlPandaSimConfig
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim
    from lerobot_flowcontrol.teleop import KeyboardPolicySource

    policy, pre, post = load_policy(policy_path)
    cfg = {k: v for k, v in INNER.items() if k != "type"}
    robot = FlowControlPandaSim(FlowControlPandaSimConfig(**cfg))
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
    return np.asarray(out) * 1000


def remote(policy_path: str, keys: str, seconds: float, port: int) -> tuple[int, float, float]:
    from lerobot_flowcontrol.remote_inference.config import server_config

    endpoint = f"tcp/127.0.0.1:{port}"
    semantics = server_config(policy_path)["semantics"]  # what the server declares for the checkpoint
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with tempfile.TemporaryDirectory() as tmp:
        server = subprocess.Popen(
            [
                str(BIN / "lerobot-flowcontrol"),
                "policy-server",
                f"--policy.path={policy_path}",
                "--deployment=bench",
                f'--zenoh.listen_endpoints=["{endpoint}"]',
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
            cwd=tmp,
        )
        try:
            for line in server.stdout:
                if "Policy server ready" in line:
                    break
            else:
                raise SystemExit("the policy server did not start")
            r = subprocess.run(
                [
                    str(BIN / "lerobot-rollout"),
                    "--inference.type=remote",
                    f"--inference.endpoint={endpoint}",
                    "--inference.deployment=bench",
                    f"--inference.semantics={semantics}",
                    "--inference.refill_seconds=1.0",
                    "--robot.type=flowcontrol_tap",
                    f"--robot.inner={json.dumps(INNER)}",
                    f"--robot.key_source={keys}",
                    "--robot.environment_state=true",
                    "--fps=15",
                    f"--duration={seconds}",
                    "--strategy.type=base",
                    "--return_to_initial_position=false",
                    "--task=put the block in the hole",
                ],
                capture_output=True,
                text=True,
                env=env,
                cwd=tmp,
            )
        finally:
            server.terminate()
            server.wait(timeout=30)
    out = r.stdout + r.stderr
    m = re.search(r"(\d+) reached the robot; key-to-action latency mean ([\d.]+) ms, p95 ([\d.]+) ms", out)
    if r.returncode != 0 or m is None:
        raise SystemExit(f"the remote rollout failed (rc {r.returncode}):\n{out[-3000:]}")
    return int(m[1]), float(m[2]), float(m[3])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=30.0, help="run length of each path (default: 30)")
    p.add_argument(
        "--port", type=int, default=17461, help="loopback port of the policy server's Zenoh endpoint"
    )
    a = p.parse_args()

    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.plugin import register

    register()
    path = str(checkpoint_path("pi05_two_block"))
    keys = _schedule(a.seconds)
    ms = local(path, keys, a.seconds)
    rows = {
        "local (sync)": (ms.size, ms.mean(), np.percentile(ms, 95)),
        "remote, loopback": remote(path, keys, a.seconds, a.port),
    }
    print(f"\nkey-to-action latency, pi05_two_block, simulated Panda at 15 fps, keys {keys}")
    print(f"{'path':<18} {'changes':>7} {'mean ms':>8} {'p95 ms':>8}")
    for name, (n, mean, p95) in rows.items():
        print(f"{name:<18} {n:>7} {mean:>8.1f} {p95:>8.1f}")


if __name__ == "__main__":
    main()
