"""``lerobot-flowcontrol train``: LeRobot's own ``lerobot-train`` with the in-memory frame reader."""

from __future__ import annotations

import sys

from .frame_reader import preload


def train_main(argv: list[str]) -> None:
    """Run LeRobot's own ``lerobot-train`` with the in-memory reader for state-only datasets."""
    from lerobot.scripts import lerobot_train

    make = lerobot_train.make_train_eval_datasets

    def make_preloaded(cfg):
        dataset, eval_dataset = make(cfg)
        for d in (dataset, eval_dataset):
            if d is not None:
                preload(d)
        return dataset, eval_dataset

    lerobot_train.make_train_eval_datasets = make_preloaded
    sys.argv = ["lerobot-train", *argv]
    try:
        lerobot_train.main()
    finally:
        lerobot_train.make_train_eval_datasets = make
