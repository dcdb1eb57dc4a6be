"""``lerobot-flowcontrol recover``: rebuild a dataset whose lerobot-record was killed, from its crash journal."""

from __future__ import annotations

import argparse

HELP = "rebuild a dataset whose lerobot-record was killed, from its crash journal"
DESCRIPTION = "After lerobot-record was killed (kill -9, a power cut, an OOM kill) while a plugin robot recorded, rebuild ROOT as a valid LeRobotDataset of every episode it had saved (only the episode in progress is lost), with its steering features and labels; the crashed files are moved to ROOT.crashed. Then record on with lerobot-record --resume=true."


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("root", help="the dataset root given to lerobot-record (--dataset.root)")


def run(args: argparse.Namespace) -> int:
    from lerobot_flowcontrol.data.recover import recover

    report = recover(args.root)
    print(f"recovered: {report.summary()}")
    print(f"record on with: lerobot-record ... --dataset.root={report.root} --resume=true")
    return 0
