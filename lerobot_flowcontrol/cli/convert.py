"""``lerobot-flowcontrol convert``: turn a pi0 / pi0.5 / SmolVLA checkpoint into a steerable *_fc one."""

from __future__ import annotations

import argparse

HELP = "turn a pi0 / pi0.5 / SmolVLA checkpoint into a steerable *_fc one"
DESCRIPTION = "Copy a pi0 / pi0.5 / SmolVLA checkpoint (local dir or hub id) to DST as pi0_fc / pi05_fc / smolvla_fc. Weights and processor files are copied unchanged; a load check then verifies every weight."


def _parse_dims(text: str) -> list[int]:
    text = text.strip().strip("[]")
    if not text:
        return []
    try:
        return [int(x) for x in text.split(",")]
    except ValueError as e:
        raise argparse.ArgumentTypeError(
            f"dims must be comma-separated integers like 0,2,4; got {text!r}"
        ) from e


def _add_steering_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "steering (stored in the converted config; change later with --policy.steering.*)"
    )
    g.add_argument(
        "--mode",
        choices=["set", "add"],
        default="set",
        help="write the user action into the noise, or add it (default: set)",
    )
    g.add_argument("--tau", type=int, default=8, help="number of leading chunk steps steered (default: 8)")
    g.add_argument(
        "--dims",
        type=_parse_dims,
        default=[],
        help="comma-separated action dims to steer (default: the embodiment's arm joints)",
    )
    g.add_argument(
        "--scale", type=float, default=1.0, help="multiplier on the normalised user action (default: 1)"
    )
    g.add_argument(
        "--perturb-steps",
        type=int,
        default=0,
        help="K: also push the first K Euler steps toward the user action (default: 0)",
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    from lerobot_flowcontrol.embodiment import EMBODIMENTS

    p.add_argument(
        "src", help="checkpoint directory, or a hub repo id such as lerobot/pi05_droid (needs the network)"
    )
    p.add_argument("dst", help="output directory")
    p.add_argument("--overwrite", action="store_true", help="replace DST if it exists")
    p.add_argument(
        "--no-check", action="store_true", help="skip loading the converted policy to compare weights"
    )
    p.add_argument(
        "--tokenizer-name",
        default=None,
        help="tokenizer for processors built from scratch (e.g. a local directory)",
    )
    p.add_argument(
        "--embodiment",
        choices=sorted(EMBODIMENTS),
        default=None,
        help="the robot the policy was trained on (default: panda, DROID's Franka)",
    )
    _add_steering_args(p)


def run(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.checkpoints.convert import check_loads, convert_checkpoint
    from lerobot_flowcontrol.core.config import SteeringConfig

    steering = SteeringConfig(
        mode=args.mode, tau=args.tau, dims=args.dims, scale=args.scale, perturb_steps=args.perturb_steps
    )
    dst = convert_checkpoint(
        args.src,
        args.dst,
        steering=steering,
        tokenizer_name=args.tokenizer_name,
        embodiment=args.embodiment,
        overwrite=args.overwrite,
        check=False,
    )
    print(f"wrote {dst}")
    if not args.no_check:
        counts = check_loads(dst)
        print(
            f"load check passed: all {counts['tensors']} tensors ({counts['parameters'] / 1e6:.1f} M parameters) equal to the checkpoint"
        )
    print(f"use it with --policy.path={dst}")
    return 0
