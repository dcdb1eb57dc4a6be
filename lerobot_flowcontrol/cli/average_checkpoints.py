"""``lerobot-flowcontrol average-checkpoints``: average the weights of a training run's checkpoints (SWA) into one."""

from __future__ import annotations

import argparse

HELP = "average the weights of a training run's checkpoints (SWA) into one"
DESCRIPTION = "Write a checkpoint whose weights are the mean of the given checkpoints' weights (config and processors from the last). Give either pretrained_model folders or --run with a lerobot-train --output_dir (all its checkpoints at >= --from-step)."


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoints", nargs="*", help="pretrained_model folders of one training run")
    p.add_argument("--run", default=None, help="a lerobot-train --output_dir: average its saved checkpoints")
    p.add_argument(
        "--from-step",
        type=int,
        default=0,
        help="with --run: only checkpoints at this step or later (default: 0)",
    )
    p.add_argument("--out", required=True, help="output checkpoint folder (use it with --policy.path)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")


def run(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.checkpoints.averaging import average_checkpoints, run_checkpoints
    from lerobot_flowcontrol.core.errors import InvalidInputError

    if bool(args.run) == bool(args.checkpoints):
        raise InvalidInputError("give either checkpoint folders or --run OUTPUT_DIR, not both or neither")
    paths = run_checkpoints(args.run, args.from_step) if args.run else args.checkpoints
    out = average_checkpoints(paths, args.out, overwrite=args.overwrite)
    print(
        f"averaged {len(paths)} checkpoints ({', '.join(str(p) for p in paths)}) into {out}; "
        f"use it with --policy.path={out}"
    )
    return 0
