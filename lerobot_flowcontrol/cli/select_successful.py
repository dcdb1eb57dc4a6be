"""``lerobot-flowcontrol select-successful``: copy only the successful episodes of a dataset (for fine-tuning)."""

from __future__ import annotations

import argparse

HELP = "copy only the successful episodes of a dataset (for fine-tuning)"
DESCRIPTION = "Write the episodes of SRC labelled successful (meta/flowcontrol_episodes.jsonl from the keyboard teleop or make-demos, else next.success) to a new dataset DST."


def add_arguments(p: argparse.ArgumentParser) -> None:
    from lerobot_flowcontrol.data.selection import STATS_CHOICES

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


def run(args: argparse.Namespace) -> int:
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
