"""``lerobot-flowcontrol play``: steer a shipped (or given) policy in the simulation from a web page, watching the cameras."""

from __future__ import annotations

import argparse

HELP = "steer a shipped (or given) policy in the simulation from a web page, watching the cameras"
DESCRIPTION = "Run the simulation with a steerable policy and serve a live page: the scene and wrist cameras, the keys held, the steering settings, IC alignment, episode time and result, and which object was chosen with and without steering. Open the printed URL and hold the arrow keys; r starts a new seeded episode, space pauses."


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--robot", choices=["panda", "so101"], default="panda", help="simulated robot (default: panda)"
    )
    p.add_argument("--task", default="two_block", help="the robot's task (default: two_block)")
    p.add_argument(
        "--policy",
        default=None,
        help="a shipped checkpoint's name (lerobot-flowcontrol checkpoint --help) or a checkpoint path "
        "(default: the robot's shipped checkpoint for the task)",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="bind address (default: 127.0.0.1; any other needs the token printed in the URL)",
    )
    p.add_argument("--port", type=int, default=8765, help="the page's port (default: 8765; 0: a free one)")
    p.add_argument("--seed", type=int, default=0, help="episode i uses env seed SEED + i (default: 0)")
    p.add_argument(
        "--step-locked",
        action="store_true",
        help="advance the sim one control tick per policy step as fast as it goes, not in real time "
        "(tests, slow machines)",
    )
    p.add_argument("--start-paused", action="store_true", help="start paused (space goes on)")
    p.add_argument("--image-size", type=int, default=224, help="camera height = width (default: 224)")
    p.add_argument(
        "--next-episode-s",
        type=float,
        default=3.0,
        help="seconds between an episode's end and the next one (0: wait for r) (default: 3)",
    )
    p.add_argument("--keymap", choices=["arrows", "ijkl"], default="arrows", help="key map (default: arrows)")
    p.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads for the policy (default: 1, fastest for the shipped small policies; 0: torch's default)",
    )


def run(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.experiments.play import PlayConfig, play

    from . import config_from_args

    stats = play(config_from_args(PlayConfig, args, threads=args.threads or None))
    print(f"chosen with steering: {stats.counts_steered}; without: {stats.counts_unsteered}")
    return 0
