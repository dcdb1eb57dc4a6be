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


def main(repeats: int = 50, device: str = "cpu") -> None:
    print("Steering overhead: median predict_action_chunk time, interleaved calls, same model and input")
    for k in (0, 4):
        r = steering_overhead_tiny_pi05(repeats, device, perturb_steps=k)
        print(f"  {r['model']} on {r['device']}, K={k}: unsteered {r['unsteered_ms']:.2f} ms, "
              f"steered {r['steered_ms']:.2f} ms, ratio {r['ratio']:.3f} ({r['repeats']} calls each)")
