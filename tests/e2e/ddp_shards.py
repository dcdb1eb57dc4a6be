"""Run by ``torchrun --nproc_per_node N`` from ``test_distributed_train.py``: each rank draws batches
from a LeRobotDataset served by the package's in-memory reader, through the sampler and the
accelerate-prepared DataLoader ``lerobot-train`` builds, and writes the frame indices it saw."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch
from accelerate import Accelerator
from lerobot.datasets import EpisodeAwareSampler
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_flowcontrol.data.frame_reader import InMemoryFrames, preload


def main(root: str, out: str, batch_size: int, steps: int) -> None:
    accelerator = Accelerator(cpu=True)
    dataset = LeRobotDataset("local/shards", root=root)
    assert preload(dataset) and isinstance(dataset.reader.hf_dataset, InMemoryFrames)
    sampler = EpisodeAwareSampler(
        dataset.meta.episodes["dataset_from_index"],
        dataset.meta.episodes["dataset_to_index"],
        episode_indices_to_use=dataset.episodes,
        shuffle=True,
        seed=0,
        absolute_to_relative_idx=dataset.absolute_to_relative_idx,
    )
    plain = torch.utils.data.DataLoader(dataset, batch_size=batch_size, sampler=sampler, num_workers=0)
    # What one process would draw: the same sampler, unsharded (the order is a function of the seed).
    reference = [
        batch["index"].tolist()
        for _, batch in zip(range(steps * accelerator.num_processes), plain, strict=False)
    ]
    loader = accelerator.prepare(
        torch.utils.data.DataLoader(dataset, batch_size=batch_size, sampler=sampler, num_workers=0)
    )
    batches, images = [], {}
    for _, batch in zip(range(steps), loader, strict=False):
        batches.append(batch["index"].tolist())
        for key in (k for k in batch if k.startswith("observation.images.")):
            frames = batch[key]
            images[key] = [list(frames.shape), float(frames.min()), float(frames.max())]
    Path(out, f"rank{accelerator.process_index}.json").write_text(
        json.dumps(
            {"world": accelerator.num_processes, "batches": batches, "reference": reference, "images": images}
        )
    )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
