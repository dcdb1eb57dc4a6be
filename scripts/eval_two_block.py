#!/usr/bin/env python
"""two_block in closed loop, paired on the same seeds: autonomous; the keyboard user path (hold
"left" until the arm heads to the left block, then let go) at several tau; the paper's joint-1
protocol (set / add joint 1 = +1 normalised at every chunk); expert hand-overs to each block.
Prints a markdown table (reached / picked / placed per side, success, time, IC alignment), the
first-chunk decision analysis, and writes JSON + plots to --out.

    python scripts/eval_two_block.py --episodes 60            # the shipped policy, full sweep
    python scripts/eval_two_block.py --policy PATH --episodes 10 --joint-taus --no-handover
    python scripts/eval_two_block.py --robot so101 --episodes 60   # the SO-101's
    python scripts/eval_two_block.py --policy $(lerobot-flowcontrol checkpoint two_block_ee)  # ee_delta actions

On the SO-101 the keyboard press is held until the gripper is within 2 cm of the left block
sideways (the Panda's 5 cm scaled to the arm) and the hand-over lasts 1 s (30 steps).
"""

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--robot", choices=["panda", "so101"], default="panda", help="simulated robot (default: panda)"
    )
    p.add_argument(
        "--policy",
        default=None,
        help="steerable policy checkpoint (default: the shipped two_block, or so101_two_block with --robot so101)",
    )
    p.add_argument("--episodes", type=int, default=60)
    p.add_argument(
        "--seed", type=int, default=100000, help="first env seed (default: 100000, unseen in demos)"
    )
    p.add_argument("--keyboard-taus", type=int, nargs="*", default=[4, 8, 16])
    p.add_argument(
        "--joint-taus",
        type=int,
        nargs="*",
        default=None,
        help="the paper's joint-1 protocol at these tau (default: 2 4 6 8 for joint-velocity policies; none "
        "for joint-position ones like the SO-101's, where +1 on joint 1 is an absolute target, not a turn, "
        "nor for end-effector-delta ones, which have no joint 1)",
    )
    p.add_argument("--joint-modes", nargs="*", default=["set", "add"], choices=["set", "add"])
    p.add_argument("--no-handover", action="store_true", help="skip the expert hand-over conditions")
    p.add_argument(
        "--decision-seeds", type=int, default=5, help="start states for the first-chunk analysis (0: skip)"
    )
    p.add_argument("--out", default="outputs/eval_two_block")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    p.add_argument(
        "--threads", type=int, default=1, help="torch threads (default 1: fastest for a 1 M-parameter policy)"
    )
    a = p.parse_args()
    from pathlib import Path

    import torch

    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments import two_block as tb
    from lerobot_flowcontrol.experiments.rollouts import load_policy, policy_env_kwargs
    from lerobot_flowcontrol.sim.robots import sim_robot

    torch.set_num_threads(a.threads)
    path = a.policy or str(checkpoint_path("two_block" if a.robot == "panda" else "so101_two_block"))
    policy, pre, post = load_policy(path, device=a.device)
    space = policy.action_layout.space
    # The env acts in the policy's action space and renders the policy's cameras, if it has any.
    env = sim_robot(a.robot).make_env("two_block", **policy_env_kwargs(policy))
    if a.joint_taus is None:
        a.joint_taus = [2, 4, 6, 8] if space == "joint_velocity" else []
    elif a.joint_taus and space != "joint_velocity":
        p.error(
            f"--joint-taus: the joint-1 protocol turns the Panda's joint 1 by velocity; this policy acts in {space}"
        )
    stem = "two_block" if a.robot == "panda" else f"{a.robot}_two_block"
    conds = tb.conditions(a.keyboard_taus, a.joint_taus, a.joint_modes, handover=not a.no_handover)
    seeds = range(a.seed, a.seed + a.episodes)
    rows, episodes = tb.sweep(policy, pre, post, env, conds, seeds)
    out = Path(a.out)
    extra = {"policy": path, "robot": a.robot, "seeds": [a.seed, a.seed + a.episodes - 1]}
    if a.decision_seeds:
        extra["decision"] = tb.decision_dims(policy, pre, env, range(a.seed, a.seed + a.decision_seeds))
    print(tb.table(rows))
    if "decision" in extra:
        d = extra["decision"]
        layout = policy.action_layout
        gaps = ", ".join(f"{layout.names[i]} {d['gap_per_dim'][i]:.2f}" for i in layout.arm_dims)
        print(
            f"\nfirst chunk at the start state: {100 * d['first_chunk_left_share']:.0f}% head left; "
            f"left-right gap per dim (normalised, first 8 steps): {gaps}"
        )
    js = tb.save(rows, out, extra, stem=f"{stem}_sweep")
    figs = [
        tb.plot(rows, out / f"{stem}_sweep.png", title="" if a.robot == "panda" else f"{a.robot} "),
        tb.alignment_plot(episodes, out / f"{stem}_alignment.png", env.control_hz),
    ]
    print(f"\nwrote {js}, " + ", ".join(str(f) for f in figs if f))


if __name__ == "__main__":
    main()
