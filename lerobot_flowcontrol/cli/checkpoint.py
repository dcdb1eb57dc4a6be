"""``lerobot-flowcontrol checkpoint``: print the path of a checkpoint shipped in the package (for --policy.path)."""

from __future__ import annotations

import argparse

HELP = "print the path of a checkpoint shipped in the package (for --policy.path)"
DESCRIPTION = None


def add_arguments(p: argparse.ArgumentParser) -> None:
    from lerobot_flowcontrol.checkpoints import available_checkpoints

    p.add_argument("name", help=f"one of: {', '.join(available_checkpoints()) or '(none shipped yet)'}")


def run(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.checkpoints import checkpoint_path

    print(checkpoint_path(args.name))
    return 0
