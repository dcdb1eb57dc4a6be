"""``lerobot-flowcontrol bench``: measure what steering costs: chunk time steered vs unsteered, key press to steered action, IK, env step rate, evaluation episodes per minute."""

from __future__ import annotations

import argparse

HELP = "measure what steering costs: chunk time steered vs unsteered, key press to steered action, IK, env step rate, evaluation episodes per minute"
DESCRIPTION = None


def add_arguments(p: argparse.ArgumentParser) -> None:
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


def run(args: argparse.Namespace) -> int:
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
