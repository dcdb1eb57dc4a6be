"""``lerobot-flowcontrol relabel``: run a policy in the sim and label the states it visits with the scripted expert (DAgger)."""

from __future__ import annotations

import argparse

HELP = "run a policy in the sim and label the states it visits with the scripted expert (DAgger)"
DESCRIPTION = "Run --policy in the simulated Panda (steered by --operator if given) and write the frames up to its first grasp (through a missed one with --label-misses), each with the expert's action for that state (the expert planned for the object the policy went for), as a LeRobotDataset with make-demos' features."


def add_arguments(p: argparse.ArgumentParser) -> None:
    from lerobot_flowcontrol.experiments.relabel import MISS_WINDOW_S, TASKS as RELABEL_TASKS
    from lerobot_flowcontrol.sim.operators import SKILLS as OPERATOR_SKILLS

    p.add_argument("--policy", required=True, help="a state-only checkpoint directory (as --policy.path)")
    p.add_argument("--task", required=True, choices=RELABEL_TASKS)
    p.add_argument(
        "--episodes", type=int, required=True, help="episodes to run (those that close add frames)"
    )
    p.add_argument("--out", required=True, help="dataset root directory (refused if it exists)")
    p.add_argument(
        "--seed", type=int, default=900_000, help="episode i uses env seed SEED + i (default: 900000)"
    )
    p.add_argument("--gap-cm", type=int, default=4, help="five_block: gap between blocks in cm (default: 4)")
    p.add_argument(
        "--operator",
        default=None,
        choices=sorted(OPERATOR_SKILLS),
        help="a simulated operator steering the policy, so its steered states are labelled too (default: none)",
    )
    p.add_argument(
        "--repo-id", default=None, help="dataset repo id (default: local/flowcontrol_<task>_relabel)"
    )
    p.add_argument("--careful-place", action="store_true", help="the expert's option, as in make-demos")
    p.add_argument("--careful-grasp", action="store_true", help="the expert's option, as in make-demos")
    p.add_argument(
        "--n-action-steps",
        type=int,
        default=None,
        help="actions the policy executes per chunk (default: the checkpoint's n_action_steps)",
    )
    p.add_argument(
        "--label-misses",
        action="store_true",
        help=f"when the policy's first close lifts nothing, go on labelling {MISS_WINDOW_S:g} s after it, as an episode of "
        "its own, with the expert re-planned (it opens and goes back for the object), until the policy "
        "closes again after opening or the expert would lift",
    )
    p.add_argument("--device", default="cpu", help="torch device (default: cpu)")


def run(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.experiments.relabel import RelabelConfig, relabel

    from . import config_from_args

    cfg = config_from_args(RelabelConfig, args)
    stats = relabel(cfg)
    misses = (
        f"; {stats['misses_labelled']} missed the first grasp and were labelled through it"
        if cfg.label_misses
        else ""
    )
    print(
        f"relabelled {stats['kept']} of {stats['episodes']} episodes ({stats['frames']} frames{misses}; the policy "
        f"succeeded in {stats['policy_success']}) into {args.out}; merge it with the demos "
        "(lerobot-edit-dataset --operation.type merge) and train on both"
    )
    return 0
