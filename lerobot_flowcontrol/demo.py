"""A short, offline steering demonstration on a tiny real pi0.5 (``lerobot-flowcontrol demo``).

Builds a tiny ``pi05`` checkpoint with LeRobot's own classes, converts it to ``pi05_fc``, then
samples chunks for the same observations and the same noise with and without steering, and
prints what steering changed. The weights are untrained, so this shows the mechanics (where the
user action enters, how far the flow moves it), not task behaviour.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch


def run_demo(out_dir: str | Path = "outputs/demo", seed: int = 0, batch: int = 16) -> int:
    from lerobot_flowcontrol.steering import SteeringConfig
    from lerobot_flowcontrol.tiny import load_tiny_pi05_fc, tiny_observation, tiny_pi_models

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tiny_pi_models():
        policy, pre, dst = load_tiny_pi05_fc(out, seed=seed)
        obs = pre(tiny_observation(batch_size=batch, seed=seed))
        noise = torch.randn(batch, policy.config.chunk_size, policy.config.max_action_dim,
                            generator=torch.Generator().manual_seed(seed))
        base = policy.predict_action_chunk(obs, noise=noise.clone())
        target = -1.0  # normalised: joint 1 at its 1st percentile
        u = policy.action_normalizer.unnormalize(torch.full((policy.action_dim,), target))
        rows = []
        for tau in (2, 4, 8, 16):
            for k in (0, 4):
                policy.config.steering = SteeringConfig(mode="set", tau=tau, dims=[0], perturb_steps=k)
                steered = policy.predict_action_chunk(obs, noise=noise.clone(), steer_action=u)
                d = policy.last_steering_diagnostics
                rows.append({
                    "tau": tau, "K": k,
                    "joint1_mean_unsteered": base[:, :tau, 0].mean().item(),
                    "joint1_mean_steered": steered[:, :tau, 0].mean().item(),
                    "joint1_dist_to_target_unsteered": (base[:, :tau, 0] - target).abs().mean().item(),
                    "joint1_dist_to_target_steered": (steered[:, :tau, 0] - target).abs().mean().item(),
                    "other_dims_change": (steered - base)[:, :, 1:].abs().mean().item(),
                    "later_steps_change": (steered - base)[:, tau:, 0].abs().mean().item() if tau < base.shape[1] else 0.0,
                    "alignment": d.alignment.mean().item(), "displacement": d.displacement.mean().item(),
                })
    print(f"\nFlow steering on a tiny real pi0.5 ({batch} samples, same noise; 'set' joint 1 to -1 normalised)")
    print("joint 1 over the steered steps: mean action off / on, mean |action - target| off / on;")
    print("mean |change| of the other dims and of joint 1's later steps; IC alignment; displacement D")
    print(f"{'tau':>4} {'K':>2} | {'mean off':>8} {'mean on':>8} | {'dist off':>8} {'dist on':>8} | {'other dims':>10} {'later steps':>11} | {'align':>5} {'D':>5}")
    for r in rows:
        print(f"{r['tau']:>4} {r['K']:>2} | {r['joint1_mean_unsteered']:>8.3f} {r['joint1_mean_steered']:>8.3f} | "
              f"{r['joint1_dist_to_target_unsteered']:>8.3f} {r['joint1_dist_to_target_steered']:>8.3f} | "
              f"{r['other_dims_change']:>10.3f} {r['later_steps_change']:>11.3f} | {r['alignment']:>5.2f} {r['displacement']:>5.2f}")
    (out / "demo_steering.json").write_text(json.dumps(rows, indent=2))
    print(f"\nwrote {out / 'demo_steering.json'} and the checkpoint {dst} ({time.perf_counter() - t0:.1f} s)")
    return 0
