"""Samples per second through a DataLoader: LeRobot's own frame reader against the package's in-memory
one (``lerobot_flowcontrol.data.frame_reader``), on a dataset made by ``lerobot-flowcontrol make-demos``.

The items are what ``lerobot-train`` asks of a ``smallflow_fc`` policy: every observation feature at
``obs_history`` (-6, -3, 0 frames), an action chunk of 16, batches of 128 from LeRobot's
``EpisodeAwareSampler``, ``num_workers`` 0 (the shipped configs'). The two readers are timed in
turns on the same sampler order, so a busy machine slows both alike.

    python scripts/bench_frame_reader.py DATASET_ROOT [--batches 40] [--rounds 3]
"""

from __future__ import annotations

import argparse
import time

import torch


def _loader(root: str, preloaded: bool, batch_size: int):
    from lerobot.datasets import EpisodeAwareSampler
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    from lerobot_flowcontrol.data.frame_reader import preload

    meta = LeRobotDatasetMetadata("local/bench", root=root)
    fps = meta.fps
    dt = {k: [i / fps for i in (-6, -3, 0)] for k in meta.features if k.startswith("observation.")}
    dt["action"] = [i / fps for i in range(16)]
    ds = LeRobotDataset("local/bench", root=root, delta_timestamps=dt)
    if preloaded and not preload(ds):
        raise SystemExit("the in-memory reader refused this dataset")
    sampler = EpisodeAwareSampler(
        ds.meta.episodes["dataset_from_index"],
        ds.meta.episodes["dataset_to_index"],
        episode_indices_to_use=ds.episodes,
        shuffle=True,
        seed=0,
    )
    return torch.utils.data.DataLoader(ds, batch_size=batch_size, sampler=sampler, num_workers=0)


def _rate(loader, batches: int) -> float:
    it = iter(loader)
    next(it)  # the first batch pays for opening the files
    n, t0 = 0, time.perf_counter()
    for _, batch in zip(range(batches), it, strict=False):
        n += len(batch["index"])
    return n / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root")
    p.add_argument("--batches", type=int, default=40)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--batch-size", type=int, default=128)
    a = p.parse_args()
    t0 = time.perf_counter()
    lerobot = _loader(a.root, False, a.batch_size)
    t1 = time.perf_counter()
    memory = _loader(a.root, True, a.batch_size)
    t2 = time.perf_counter()
    print(f"set-up: LeRobot's reader {t1 - t0:.2f} s, in-memory reader {t2 - t1:.2f} s (incl. preload)")
    rates: dict[str, list[float]] = {"lerobot": [], "in-memory": []}
    for _ in range(a.rounds):
        rates["lerobot"].append(_rate(lerobot, a.batches))
        rates["in-memory"].append(_rate(memory, a.batches))
    for name, r in rates.items():
        print(
            f"{name:>10}: {' '.join(f'{x:8.0f}' for x in r)} samples/s  (median {sorted(r)[len(r) // 2]:.0f})"
        )
    med = {k: sorted(v)[len(v) // 2] for k, v in rates.items()}
    print(f"in-memory / LeRobot: {med['in-memory'] / med['lerobot']:.1f}x")


if __name__ == "__main__":
    main()
