"""``lerobot-flowcontrol demo``: the main job: keyboard steering vs autonomous on a shipped two_block policy (Panda, SO-101)."""

from __future__ import annotations

import argparse

HELP = "the main job: keyboard steering vs autonomous on a shipped two_block policy (Panda, SO-101)"
DESCRIPTION = "Autonomous vs the keyboard user path at tau 4/8/16 on the same seeds, with a table, a plot and an image strip (offline, CPU, a few minutes)."


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="outputs/demo", help="output directory (default: outputs/demo)")
    p.add_argument(
        "--seed", type=int, default=None, help="first env seed (default: 200000; 0 for --tiny-pi05)"
    )
    p.add_argument("--episodes", type=int, default=30, help="paired episodes per condition (default: 30)")
    p.add_argument(
        "--robot",
        choices=["panda", "so101", "both"],
        default="panda",
        help="simulated robot: panda, so101 (files prefixed so101_) or both, one after the other "
        "(default: panda)",
    )
    p.add_argument(
        "--policy",
        default=None,
        help="a steerable two_block policy: a shipped checkpoint's name (two_block, pi05_two_block, ...; "
        "`lerobot-flowcontrol checkpoint` lists them) or a checkpoint directory (default: the robot's "
        "shipped two_block / so101_two_block)",
    )
    p.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    p.add_argument(
        "--tiny-pi05",
        action="store_true",
        help="instead: steer a tiny real pi0.5 (untrained) and print what steering changed in its chunks",
    )


def run(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.core.errors import InvalidInputError
    from lerobot_flowcontrol.experiments.demo import run_demo, run_tiny_pi05_demo

    if args.tiny_pi05:
        return run_tiny_pi05_demo(out_dir=args.out, seed=args.seed if args.seed is not None else 0)
    robots = ["panda", "so101"] if args.robot == "both" else [args.robot]
    if args.policy and len(robots) > 1:
        raise InvalidInputError(
            "--policy names one robot's checkpoint: pass --robot panda or --robot so101 with it"
        )
    for robot in robots:
        rc = run_demo(
            out_dir=args.out,
            seed=args.seed if args.seed is not None else 200000,
            episodes=args.episodes,
            policy_path=args.policy,
            device=args.device,
            robot=robot,
        )
        if rc:
            return rc
    return 0
