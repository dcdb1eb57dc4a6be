"""``lerobot-flowcontrol make-demos``: record scripted-expert demonstrations as a LeRobotDataset."""

from __future__ import annotations

import argparse

HELP = "record scripted-expert demonstrations as a LeRobotDataset"
DESCRIPTION = "Run the task's scripted expert in simulation and write a LeRobotDataset v3 (only successful episodes unless --keep-failed)."


def add_arguments(p: argparse.ArgumentParser) -> None:
    from lerobot_flowcontrol.data.demos import IMAGE_MODES, PHASES
    from lerobot_flowcontrol.embodiment import ACTION_SPACES
    from lerobot_flowcontrol.sim.robots import SIM_ROBOTS
    from lerobot_flowcontrol.sim.tasks import (
        ALLOWED_GAPS_CM,
        CUP_ORDERS,
        PUSH_RETARGETS,
        RETARGET_PHASES,
        TASKS,
    )

    p.add_argument("--task", required=True, choices=TASKS)
    p.add_argument(
        "--robot",
        choices=SIM_ROBOTS,
        default="panda",
        help="simulated robot: panda (DROID-like Franka, all tasks) or so101 (two_block; actions are "
        "so101_follower's joint positions in degrees) (default: panda)",
    )
    p.add_argument("--episodes", type=int, required=True, help="number of episodes to keep")
    p.add_argument(
        "--out", required=True, help="dataset root directory (refused if it exists, unless --resume)"
    )
    p.add_argument("--repo-id", default=None, help="dataset repo id (default: local/flowcontrol_<task>)")
    p.add_argument("--images", choices=IMAGE_MODES, default="video", help="camera storage (default: video)")
    p.add_argument(
        "--image-size", type=int, default=224, help="camera height = width in pixels (default: 224)"
    )
    p.add_argument("--seed", type=int, default=0, help="episode i uses env seed SEED + i (default: 0)")
    p.add_argument(
        "--noise",
        type=float,
        default=0.08,
        help="execution noise in rad/s during transit (integrated into the joint targets for "
        "position-controlled robots); recorded actions stay clean (default: 0.08)",
    )
    p.add_argument(
        "--push-prob",
        type=float,
        default=0.0,
        help="share of episodes with a keyboard-like sideways push early on that the expert recovers "
        "from; recorded actions stay clean (default: 0)",
    )
    p.add_argument(
        "--push-start-s",
        type=float,
        nargs=2,
        metavar=("FIRST", "LAST"),
        default=None,
        help="a push starts between FIRST and LAST seconds after reset (default: the robot's window while "
        "the choice is made: 0-1.7 s on the Panda, 0-0.5 s on the SO-101)",
    )
    p.add_argument(
        "--retarget-phases",
        nargs="+",
        choices=RETARGET_PHASES,
        default=None,
        help="a push in one of these expert phases can change the expert's object (--push-retarget); "
        "in grasp and lift it first sets the object in its gripper down; after them the expert returns "
        "to its own (default: approach; five_block: none, its pushes return to the expert's block "
        "unless phases are given; cup_stack: none allowed)",
    )
    p.add_argument(
        "--push-retarget",
        choices=PUSH_RETARGETS,
        default="nearest",
        help="nearest: a push that ends nearer another object means that one; toward: 0.3 s into a push, "
        "the next object in its direction is the target, and the rest of the push agrees with the labels "
        "(for demos with late pushes: the arm is then over its object and rarely pushed past the "
        "midpoint) (default: nearest)",
    )
    p.add_argument(
        "--gap-cm", type=int, choices=ALLOWED_GAPS_CM, default=4, help="five_block gap (default: 4)"
    )
    p.add_argument(
        "--left-prob",
        type=float,
        default=0.15,
        help="two_block: share of demos taking the left block (default: 0.15)",
    )
    p.add_argument(
        "--wrong-marker-prob",
        type=float,
        default=0.47,
        help="marker_bowl: share picking a wrong marker (default: 0.47)",
    )
    p.add_argument(
        "--cup-order",
        choices=CUP_ORDERS,
        default="random",
        help="cup_stack: random (a fresh base and order per episode) or index (cup_1 on cup_0, then "
        "cup_2: the cups' order in observation.environment_state, so a state policy can tell which "
        "cup the demo goes for) (default: random)",
    )
    p.add_argument(
        "--keep-failed", action="store_true", help="keep failed episodes too (labelled by next.success)"
    )
    p.add_argument(
        "--careful-place",
        action="store_true",
        help="two_block / five_block: aim the held block (not the TCP) at the hole, lower slowly "
        "and release just above the rim (a more precise place to learn)",
    )
    p.add_argument(
        "--careful-grasp",
        action="store_true",
        help="the Panda's tasks: descend the last 3 cm slowly and settle before closing (marker_bowl: "
        "a policy learns to close at the marker's height, not above it)",
    )
    p.add_argument(
        "--approach-jitter",
        type=float,
        default=0.0,
        metavar="M",
        help="the Panda's tasks: start each descent up to M metres (x and y) off the grasp point, so "
        "every grasp ends with a sideways correction (five_block: a policy learns to centre on the "
        "block under it; keep M under half the blocks' spacing: 0.008 / 0.016 / 0.024 at gaps 0 / 2 / "
        "4 cm); default 0",
    )
    p.add_argument(
        "--action-mode",
        choices=ACTION_SPACES,
        default=None,
        help="the recorded action space (the env's --env.action_mode): joint_velocity (DROID's), "
        "joint_position or ee_delta (LIBERO's 7-D end-effector deltas); default: the robot's first "
        "(joint_velocity on the Panda, joint_position on the SO-101)",
    )
    p.add_argument(
        "--start-phase",
        choices=PHASES,
        default=None,
        help="keep each episode's frames only from the expert's first step in this phase on (less 6 "
        "frames of observation history): more executions of a mode without more of its choice",
    )
    p.add_argument(
        "--max-frames",
        type=int,
        default=None,
        help="keep only each episode's first N frames (the expert still runs to its end; failed "
        "episodes are still dropped): more choices at the data's own left/right ratio "
        "without more of the rest of the task",
    )
    p.add_argument("--resume", action="store_true", help="add episodes to an existing dataset at --out")


def run(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.data.demos import DemoConfig, make_demos

    from . import config_from_args

    cfg = config_from_args(
        DemoConfig,
        args,
        push_start_s=None if args.push_start_s is None else tuple(args.push_start_s),
        retarget_phases=None if args.retarget_phases is None else tuple(args.retarget_phases),
    )
    stats = make_demos(cfg)
    print(
        f"wrote {stats['kept']} episodes to {args.out} ({stats['failed']} failed attempts skipped); "
        f"train with: lerobot-train --dataset.repo_id={cfg.repo_id or f'local/flowcontrol_{cfg.task}'} "
        f"--dataset.root={args.out}" + (" --dataset.video_backend=pyav" if args.images == "video" else "")
    )
    return 0
