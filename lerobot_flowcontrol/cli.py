"""``lerobot-flowcontrol``: the plugin's command line. ``lerobot-flowcontrol --help`` lists the subcommands.

Each subcommand imports what it needs when it runs, so ``--help`` and ``checkpoint`` answer at
once instead of loading LeRobot, torch and MuJoCo first.
"""

from __future__ import annotations

import argparse
import sys

from lerobot_flowcontrol.core.errors import FlowControlError, InvalidInputError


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


def cmd_convert(args: argparse.Namespace) -> int:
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


def cmd_average_checkpoints(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.checkpoints.averaging import average_checkpoints, run_checkpoints

    if bool(args.run) == bool(args.checkpoints):
        raise InvalidInputError("give either checkpoint folders or --run OUTPUT_DIR, not both or neither")
    paths = run_checkpoints(args.run, args.from_step) if args.run else args.checkpoints
    out = average_checkpoints(paths, args.out, overwrite=args.overwrite)
    print(
        f"averaged {len(paths)} checkpoints ({', '.join(str(p) for p in paths)}) into {out}; "
        f"use it with --policy.path={out}"
    )
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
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


def cmd_make_demos(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.data.demos import DemoConfig, make_demos

    cfg = DemoConfig(
        task=args.task,
        robot=args.robot,
        episodes=args.episodes,
        out=args.out,
        repo_id=args.repo_id,
        images=args.images,
        image_size=args.image_size,
        seed=args.seed,
        noise=args.noise,
        push_prob=args.push_prob,
        push_start_s=None if args.push_start_s is None else tuple(args.push_start_s),
        retarget_phases=None if args.retarget_phases is None else tuple(args.retarget_phases),
        gap_cm=args.gap_cm,
        left_prob=args.left_prob,
        wrong_marker_prob=args.wrong_marker_prob,
        cup_order=args.cup_order,
        keep_failed=args.keep_failed,
        careful_place=args.careful_place,
        careful_grasp=args.careful_grasp,
        approach_jitter=args.approach_jitter,
        action_mode=args.action_mode,
        start_phase=args.start_phase,
        max_frames=args.max_frames,
        resume=args.resume,
    )
    stats = make_demos(cfg)
    print(
        f"wrote {stats['kept']} episodes to {args.out} ({stats['failed']} failed attempts skipped); "
        f"train with: lerobot-train --dataset.repo_id={cfg.repo_id or f'local/flowcontrol_{cfg.task}'} "
        f"--dataset.root={args.out}" + (" --dataset.video_backend=pyav" if args.images == "video" else "")
    )
    return 0


def cmd_relabel(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.experiments.relabel import RelabelConfig, relabel

    cfg = RelabelConfig(
        policy=args.policy,
        out=args.out,
        task=args.task,
        episodes=args.episodes,
        seed=args.seed,
        gap_cm=args.gap_cm,
        operator=args.operator,
        repo_id=args.repo_id,
        careful_place=args.careful_place,
        careful_grasp=args.careful_grasp,
        n_action_steps=args.n_action_steps,
        label_misses=args.label_misses,
        device=args.device,
    )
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


def cmd_select_successful(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.data.selection import select_successful

    r = select_successful(
        args.src,
        args.dst,
        base_policy=args.base_policy,
        stats=args.stats,
        repo_id=args.repo_id,
        overwrite=args.overwrite,
    )
    print(
        f"kept {r['successful']} of {r['episodes']} episodes ({r['failed']} failed; labels from {r['label_source']}); "
        f"normalisation stats: {r['stats_from']}"
    )
    print(
        f"wrote {r['output']}; fine-tune with: lerobot-train --config_path=configs/pi05_fc_finetune.json "
        f"--dataset.root={r['output']} --policy.path=<base checkpoint>"
    )
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.data.recover import recover

    report = recover(args.root)
    print(f"recovered: {report.summary()}")
    print(f"record on with: lerobot-record ... --dataset.root={report.root} --resume=true")
    return 0


def cmd_checkpoint(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.checkpoints import checkpoint_path

    print(checkpoint_path(args.name))
    return 0


def cmd_play(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.experiments.play import PlayConfig, play

    stats = play(
        PlayConfig(
            robot=args.robot,
            task=args.task,
            policy=args.policy,
            host=args.host,
            port=args.port,
            seed=args.seed,
            step_locked=args.step_locked,
            start_paused=args.start_paused,
            image_size=args.image_size,
            next_episode_s=args.next_episode_s,
            keymap=args.keymap,
            device=args.device,
            threads=args.threads or None,
        )
    )
    print(f"chosen with steering: {stats.counts_steered}; without: {stats.counts_unsteered}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.experiments.bench import main as bench_main

    bench_main(
        repeats=args.repeats,
        device=args.device,
        presses=args.presses,
        eval_episodes=args.eval_episodes,
        browser_presses=args.browser_presses,
        escalation_episodes=args.escalation_episodes,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lerobot-flowcontrol",
        description="Flow control for LeRobot: steer frozen pi0-family policies through their flow's initial condition.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "convert",
        help="turn a pi0 / pi0.5 / SmolVLA checkpoint into a steerable *_fc one",
        description="Copy a pi0 / pi0.5 / SmolVLA checkpoint (local dir or hub id) to DST as pi0_fc / "
        "pi05_fc / smolvla_fc. "
        "Weights and processor files are copied unchanged; a load check then verifies every weight.",
    )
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
    from lerobot_flowcontrol.embodiment import EMBODIMENTS

    p.add_argument(
        "--embodiment",
        choices=sorted(EMBODIMENTS),
        default=None,
        help="the robot the policy was trained on (default: panda, DROID's Franka)",
    )
    _add_steering_args(p)
    p.set_defaults(func=cmd_convert)

    from lerobot_flowcontrol.data.demos import IMAGE_MODES, PHASES
    from lerobot_flowcontrol.embodiment import ACTION_SPACES
    from lerobot_flowcontrol.sim.robots import SIM_ROBOTS
    from lerobot_flowcontrol.sim.tasks import ALLOWED_GAPS_CM, CUP_ORDERS, RETARGET_PHASES, TASKS

    p = sub.add_parser(
        "make-demos",
        help="record scripted-expert demonstrations as a LeRobotDataset",
        description="Run the task's scripted expert in simulation and write a LeRobotDataset v3 "
        "(only successful episodes unless --keep-failed).",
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
        help="a push that ends in one of these expert phases makes the expert go for the object nearest "
        "the gripper; after it the expert returns to its own (default: approach; five_block: none, "
        "its pushes return to the expert's block unless phases are given; cup_stack: none allowed)",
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
    p.set_defaults(func=cmd_make_demos)

    from lerobot_flowcontrol.experiments.relabel import MISS_WINDOW_S, TASKS as RELABEL_TASKS
    from lerobot_flowcontrol.sim.operators import SKILLS as OPERATOR_SKILLS

    p = sub.add_parser(
        "relabel",
        help="run a policy in the sim and label the states it visits with the scripted expert (DAgger)",
        description="Run --policy in the simulated Panda (steered by --operator if given) and write the "
        "frames up to its first grasp (through a missed one with --label-misses), each with the expert's "
        "action for that state (the expert planned for the object the policy went for), as a LeRobotDataset "
        "with make-demos' features.",
    )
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
    p.set_defaults(func=cmd_relabel)

    from lerobot_flowcontrol.data.selection import STATS_CHOICES

    p = sub.add_parser(
        "select-successful",
        help="copy only the successful episodes of a dataset (for fine-tuning)",
        description="Write the episodes of SRC labelled successful (meta/flowcontrol_episodes.jsonl from "
        "the keyboard teleop or make-demos, else next.success) to a new dataset DST.",
    )
    p.add_argument("src", help="recorded dataset root")
    p.add_argument("dst", help="output dataset root")
    p.add_argument(
        "--base-policy",
        default=None,
        help="the checkpoint to fine-tune: its normalisation stats are written into DST so the fine-tuned "
        "policy keeps the same normalised (steering) space",
    )
    p.add_argument(
        "--stats",
        choices=STATS_CHOICES,
        default="base",
        help="base: the base policy's stats (default; needs --base-policy); dataset: the selected episodes'",
    )
    p.add_argument("--repo-id", default=None, help="repo id of DST (default: local/<DST name>)")
    p.add_argument("--overwrite", action="store_true", help="replace DST if it exists")
    p.set_defaults(func=cmd_select_successful)

    p = sub.add_parser(
        "recover",
        help="rebuild a dataset whose lerobot-record was killed, from its crash journal",
        description="After lerobot-record was killed (kill -9, a power cut, an OOM kill) while a plugin robot "
        "recorded, rebuild ROOT as a valid LeRobotDataset of every episode it had saved (only the episode in "
        "progress is lost), with its steering features and labels; the crashed files are moved to "
        "ROOT.crashed. Then record on with lerobot-record --resume=true.",
    )
    p.add_argument("root", help="the dataset root given to lerobot-record (--dataset.root)")
    p.set_defaults(func=cmd_recover)

    from lerobot_flowcontrol.checkpoints import available_checkpoints

    p = sub.add_parser(
        "checkpoint", help="print the path of a checkpoint shipped in the package (for --policy.path)"
    )
    p.add_argument("name", help=f"one of: {', '.join(available_checkpoints()) or '(none shipped yet)'}")
    p.set_defaults(func=cmd_checkpoint)

    p = sub.add_parser(
        "bench",
        help="measure what steering costs: chunk time steered vs unsteered, key press to "
        "steered action, IK, env step rate, evaluation episodes per minute",
    )
    p.add_argument("--repeats", type=int, default=50, help="timed calls per condition (default: 50)")
    p.add_argument(
        "--presses", type=int, default=20, help="key presses timed in the control loop (default: 20)"
    )
    p.add_argument(
        "--eval-episodes", type=int, default=5, help="episodes timed for episodes/min (default: 5)"
    )
    p.add_argument(
        "--browser-presses",
        type=int,
        default=20,
        help="key presses timed through the play page in headless Chromium (0: skip; needs chromium "
        "and chromium-driver) (default: 20)",
    )
    p.add_argument(
        "--escalation-episodes",
        type=int,
        default=6,
        help="late-press episodes measuring each escalation level's distance to the policy's own samples "
        "(0: skip) (default: 6)",
    )
    p.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda (default: cpu)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser(
        "average-checkpoints",
        help="average the weights of a training run's checkpoints (SWA) into one",
        description="Write a checkpoint whose weights are the mean of the given checkpoints' weights "
        "(config and processors from the last). Give either pretrained_model folders or "
        "--run with a lerobot-train --output_dir (all its checkpoints at >= --from-step).",
    )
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
    p.set_defaults(func=cmd_average_checkpoints)

    sub.add_parser(
        "train",
        add_help=False,
        help="lerobot-train with an in-memory frame reader for state-only datasets (same arguments; "
        "several times faster on small policies)",
    )

    sub.add_parser(
        "record-sim",
        add_help=False,
        help="lerobot-record faster than real time for the simulated robots (lerobot-record's arguments, "
        "plus --end_after_success_s); the same dataset features and labels",
    )

    sub.add_parser(
        "policy-server",
        add_help=False,
        help="lerobot-policy-server with steering, for lerobot-rollout --inference.type=remote and the "
        "flowcontrol_tap robot's --robot.key_source (--policy.path=CHECKPOINT or --config_path=FILE, then "
        "lerobot-policy-server's flags)",
    )

    p = sub.add_parser(
        "demo",
        help="the main job: keyboard steering vs autonomous on a shipped two_block policy (Panda, SO-101)",
        description="Autonomous vs the keyboard user path at tau 4/8/16 on the same seeds, with a table, "
        "a plot and an image strip (offline, CPU, a few minutes).",
    )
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
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "play",
        help="steer a shipped (or given) policy in the simulation from a web page, watching the cameras",
        description="Run the simulation with a steerable policy and serve a live page: the scene and "
        "wrist cameras, the keys held, the steering settings, IC alignment, episode time and result, "
        "and which object was chosen with and without steering. Open the printed URL and hold the "
        "arrow keys; r starts a new seeded episode, space pauses.",
    )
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
    p.set_defaults(func=cmd_play)
    return parser


def _policy_server(args: list[str]) -> int:
    from lerobot_flowcontrol.plugin import register

    register()
    from lerobot_flowcontrol.remote_inference.server import main as serve_main

    serve_main(args)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["train"]:
        # Everything after "train" is lerobot-train's own (draccus) arguments.
        from lerobot_flowcontrol.data.train import train_main

        train_main(argv[1:])
        return 0
    if argv[:1] == ["record-sim"]:
        from lerobot_flowcontrol.experiments.sim_record import record_sim_main

        try:
            record_sim_main(argv[1:])
        except FlowControlError as e:
            print(f"lerobot-flowcontrol record-sim: error: {e}", file=sys.stderr)
            return 1
        return 0
    if argv[:1] == ["policy-server"]:
        # lerobot-policy-server's flags (draccus): --config_path=FILE, --deployment=..., --model.*
        try:
            return _policy_server(argv[1:])
        except (FlowControlError, ValueError, FileNotFoundError) as e:
            print(f"lerobot-flowcontrol {argv[0]}: error: {e}", file=sys.stderr)
            return 1
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if args.command != "checkpoint":  # printing a path needs none of LeRobot's registries
        from lerobot_flowcontrol.plugin import register

        register()
    try:
        return args.func(args)
    except (
        FlowControlError,
        ValueError,
        FileNotFoundError,
        FileExistsError,
        NotADirectoryError,
        RuntimeError,
    ) as e:
        print(f"lerobot-flowcontrol {args.command}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
