"""``lerobot-flowcontrol bench``: what steering costs. Prints figures; nothing here passes or fails.

Steered and unsteered ``predict_action_chunk`` calls are interleaved in one run on the same model
and observation, so the ratio is not skewed by warm-up or machine load drift.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import torch


def _time_calls(fn_a, fn_b, repeats: int) -> tuple[list[float], list[float]]:
    a, b = [], []
    for i in range(repeats):
        for fn, out in ((fn_a, a), (fn_b, b)) if i % 2 == 0 else ((fn_b, b), (fn_a, a)):
            t = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t)
    return a, b


def steering_overhead_tiny_pi05(repeats: int = 50, device: str = "cpu", perturb_steps: int = 0) -> dict:
    from lerobot_flowcontrol.steering import SteeringConfig
    from lerobot_flowcontrol.tiny import load_tiny_pi05_fc, tiny_observation, tiny_pi_models

    with tempfile.TemporaryDirectory() as d, tiny_pi_models():
        policy, pre, _ = load_tiny_pi05_fc(Path(d), device=device)
        policy.config.steering = SteeringConfig(tau=8, perturb_steps=perturb_steps)
        obs = pre(tiny_observation())
        u = policy.action_normalizer.unnormalize(torch.full((policy.action_dim,), -1.0)).to(device)
        sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)

        def plain():
            policy.predict_action_chunk(obs)
            sync()

        def steered():
            policy.predict_action_chunk(obs, steer_action=u)
            sync()

        for _ in range(5):
            plain()
            steered()
        a, b = _time_calls(plain, steered, repeats)
    ma, mb = statistics.median(a), statistics.median(b)
    return {"model": "tiny pi05 (real PI05Policy)", "device": device, "repeats": repeats, "K": perturb_steps,
            "unsteered_ms": 1e3 * ma, "steered_ms": 1e3 * mb, "ratio": mb / ma}


def steering_cost_shipped(repeats: int = 50, device: str = "cpu", name: str = "two_block") -> list[dict]:
    """Every steering mode (flow control and the baselines) vs unsteered, on a shipped policy."""
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import load_policy
    from lerobot_flowcontrol.sim.env import FlowControlPandaEnv
    from lerobot_flowcontrol.steering import SteeringConfig

    policy, pre, _ = load_policy(str(checkpoint_path(name)), device=device)
    env = FlowControlPandaEnv(name, obs_images=False)
    o, _ = env.reset(seed=0)
    obs = pre({"observation.state": torch.from_numpy(o["agent_pos"])[None],
               "observation.environment_state": torch.from_numpy(o["environment_state"])[None], "task": [""]})
    u = policy.action_normalizer.unnormalize(torch.full((policy.action_dim,), 0.5)).to(device)
    rows = []
    for mode, k in (("set", 0), ("set", 4), ("add", 0), ("partial", 0), ("inversion", 0), ("override", 0)):
        policy.config.steering = SteeringConfig(mode=mode, tau=8, perturb_steps=k, gamma=0.5)
        a, b = _time_calls(lambda: policy.predict_action_chunk(obs), lambda: policy.predict_action_chunk(obs, steer_action=u),
                           repeats)
        ma, mb = statistics.median(a), statistics.median(b)
        rows.append({"model": f"smallflow_fc {name} (shipped)", "mode": mode, "K": k, "unsteered_ms": 1e3 * ma,
                     "steered_ms": 1e3 * mb, "ratio": mb / ma})
    return rows


def ik_solve_time(repeats: int = 500) -> float:
    """Median time of one damped-least-squares IK solve (keyboard command -> joint velocities), ms."""
    import numpy as np

    from lerobot_flowcontrol.kinematics import PandaKinematics
    from lerobot_flowcontrol.sim.robot import HOME_Q

    kin = PandaKinematics()
    twist = np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0])
    times = []
    for i in range(repeats):
        q = HOME_Q + 0.01 * np.sin(np.arange(7) + i)
        t = time.perf_counter()
        kin.joint_velocities(q, twist, position_only=True)
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main(repeats: int = 50, device: str = "cpu") -> None:
    print("Steering overhead: median predict_action_chunk time, interleaved calls, same model and input")
    for k in (0, 4):
        r = steering_overhead_tiny_pi05(repeats, device, perturb_steps=k)
        print(f"  {r['model']} on {r['device']}, K={k}: unsteered {r['unsteered_ms']:.2f} ms, "
              f"steered {r['steered_ms']:.2f} ms, ratio {r['ratio']:.3f} ({r['repeats']} calls each)")
    try:
        rows = steering_cost_shipped(repeats, device)
    except FileNotFoundError as e:
        print(f"  (shipped policy skipped: {e})")
        rows = []
    for r in rows:
        print(f"  {r['model']}, mode={r['mode']} K={r['K']}: unsteered {r['unsteered_ms']:.2f} ms, "
              f"steered {r['steered_ms']:.2f} ms, ratio {r['ratio']:.3f}")
    print(f"IK solve (Pinocchio DLS, 7 joints): {ik_solve_time():.3f} ms median")
