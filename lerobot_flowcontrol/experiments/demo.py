"""The main job, ``lerobot-flowcontrol demo`` (``make demo``): flow control on the shipped policy.

:func:`run_demo` runs, on a simulated robot's shipped two_block smallflow_fc checkpoint
(``two_block`` on the Panda, ``so101_two_block`` on the SO-101), the autonomous baseline and the
keyboard user path ("left" held until the arm heads to the left block) at tau 4 / 8 / 16 on the
same seeds, prints the table, and writes a bar plot and an image strip of one steered episode next
to the unsteered one (same seed). Offline, CPU, a few minutes per robot.

:func:`run_tiny_pi05_demo` (``--tiny-pi05``) shows the mechanics on a tiny real pi0.5 instead.
It builds a tiny ``pi05`` checkpoint with LeRobot's own classes, converts it to ``pi05_fc``, then
samples chunks for the same observations and the same noise with and without steering, and
prints what steering changed. The weights are untrained, so this shows the mechanics (where the
user action enters, how far the flow moves it), not task behaviour.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch

from lerobot_flowcontrol.checkpoints import checkpoint_path, policy_path as resolve_policy_path
from lerobot_flowcontrol.core.config import SteeringConfig
from lerobot_flowcontrol.policies.tiny import tiny_observation, tiny_pi_models
from lerobot_flowcontrol.sim.robots import sim_robot

from . import two_block as tb
from .rollouts import load_policy, policy_env_kwargs, press_left_until_near_left_block, run_episode
from .tiny_pi05 import load_tiny_pi05_fc


def run_demo(
    out_dir: str | Path = "outputs/demo",
    seed: int = 200000,
    episodes: int = 30,
    policy_path: str | None = None,
    taus=(4, 8, 16),
    device: str = "cpu",
    robot: str = "panda",
) -> int:
    """Files: ``two_block_sweep.{json,png}`` and ``two_block_strip.png``, prefixed ``so101_`` for the SO-101."""
    t0 = time.perf_counter()
    torch.set_num_threads(1)  # a policy of a few M parameters: threads cost more than they give
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = "two_block" if robot == "panda" else f"{robot}_two_block"
    sim = sim_robot(robot)
    path = resolve_policy_path(policy_path) if policy_path else str(checkpoint_path(name))
    policy, pre, post = load_policy(path, device=device)
    env = sim.make_env("two_block", **policy_env_kwargs(policy))
    conds = tb.conditions(keyboard_taus=taus, joint_taus=(), handover=False)
    seeds = range(seed, seed + episodes)
    print(
        f"flow control on the {robot}'s two_block policy {policy.name} ({path}); "
        f"{episodes} paired episodes per condition"
    )
    rows, eps = tb.sweep(policy, pre, post, env, conds, seeds)
    print()
    print(tb.table(rows))
    js = tb.save(
        rows,
        out,
        {"policy": path, "robot": robot, "seeds": [seed, seed + episodes - 1]},
        stem=f"{name}_sweep",
    )
    fig = tb.plot(rows, out / f"{name}_sweep.png", title="" if robot == "panda" else f"{robot} ")
    # One seed where the autonomous policy went right and the keyboard took it left.
    best_tau = max(rows[1:], key=lambda r: (r["placed_left"], r["reached_left"]))["tau"]
    auto, steered = eps["autonomous"], eps[f"keyboard left tau={best_tau}"]
    pick = next(
        (
            a.seed
            for a, s in zip(auto, steered, strict=True)
            if a.reached == "block_right" and s.placed == "left"
        ),
        seed,
    )
    policy.config.steering.tau = best_tau
    env_img = sim.make_env("two_block", **policy_env_kwargs(policy))
    env_img.view_size = (160, 160)  # the strip's pictures, whatever the policy's camera size
    a = run_episode(policy, pre, post, env_img, pick, frame_every=5)
    s = run_episode(
        policy, pre, post, env_img, pick, operator=press_left_until_near_left_block(), frame_every=5
    )
    strip = tb.image_strip(s, a, out / f"{name}_strip.png", env.control_hz)
    print(
        f"\nwrote {js}, {fig} and {strip} (seed {pick}, tau {best_tau}) in {time.perf_counter() - t0:.0f} s"
    )
    return 0


def run_tiny_pi05_demo(out_dir: str | Path = "outputs/demo", seed: int = 0, batch: int = 16) -> int:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tiny_pi_models():
        policy, pre, dst = load_tiny_pi05_fc(out, seed=seed)
        obs = pre(tiny_observation(batch_size=batch, seed=seed))
        noise = torch.randn(
            batch,
            policy.config.chunk_size,
            policy.config.max_action_dim,
            generator=torch.Generator().manual_seed(seed),
        )
        base = policy.predict_action_chunk(obs, noise=noise.clone())
        target = -1.0  # normalised: joint 1 at its 1st percentile
        u = policy.action_normalizer.unnormalize(torch.full((policy.action_dim,), target))
        rows = []
        for tau in (2, 4, 8, 16):
            for k in (0, 4):
                policy.config.steering = SteeringConfig(mode="set", tau=tau, dims=[0], perturb_steps=k)
                steered = policy.predict_action_chunk(obs, noise=noise.clone(), steer_action=u)
                d = policy.last_steering_diagnostics
                rows.append(
                    {
                        "tau": tau,
                        "K": k,
                        "joint1_mean_unsteered": base[:, :tau, 0].mean().item(),
                        "joint1_mean_steered": steered[:, :tau, 0].mean().item(),
                        "joint1_dist_to_target_unsteered": (base[:, :tau, 0] - target).abs().mean().item(),
                        "joint1_dist_to_target_steered": (steered[:, :tau, 0] - target).abs().mean().item(),
                        "other_dims_change": (steered - base)[:, :, 1:].abs().mean().item(),
                        "later_steps_change": (steered - base)[:, tau:, 0].abs().mean().item()
                        if tau < base.shape[1]
                        else 0.0,
                        "alignment": d.alignment.mean().item(),
                        "displacement": d.displacement.mean().item(),
                    }
                )
    print(
        f"\nFlow steering on a tiny real pi0.5 ({batch} samples, same noise; 'set' joint 1 to -1 normalised)"
    )
    print("joint 1 over the steered steps: mean action off / on, mean |action - target| off / on;")
    print("mean |change| of the other dims and of joint 1's later steps; IC alignment; displacement D")
    print(
        f"{'tau':>4} {'K':>2} | {'mean off':>8} {'mean on':>8} | {'dist off':>8} {'dist on':>8} | {'other dims':>10} {'later steps':>11} | {'align':>5} {'D':>5}"
    )
    for r in rows:
        print(
            f"{r['tau']:>4} {r['K']:>2} | {r['joint1_mean_unsteered']:>8.3f} {r['joint1_mean_steered']:>8.3f} | "
            f"{r['joint1_dist_to_target_unsteered']:>8.3f} {r['joint1_dist_to_target_steered']:>8.3f} | "
            f"{r['other_dims_change']:>10.3f} {r['later_steps_change']:>11.3f} | {r['alignment']:>5.2f} {r['displacement']:>5.2f}"
        )
    (out / "demo_steering.json").write_text(json.dumps(rows, indent=2))
    print(f"\nwrote {out / 'demo_steering.json'} and the checkpoint {dst} ({time.perf_counter() - t0:.1f} s)")
    return 0
