"""Camera frames decoded per second by LeRobot's dataset reader with torchcodec and with pyav, on a
camera dataset (e.g. one ``lerobot-flowcontrol record-sim`` recorded with ``--dataset.video=true``).

Each item decodes one frame of every camera at the current time, as ``lerobot-train`` asks for a
pi0 / pi0.5 item. Two orders: shuffled (training's, LeRobot's ``EpisodeAwareSampler``) and
sequential (a replay). The backends run in turns, so a busy machine slows both alike.

    python scripts/bench_video_decode.py DATASET_ROOT [--items 120] [--rounds 3]
"""

from __future__ import annotations

import argparse
import time

import torch


def _rate(ds, order: list[int]) -> float:
    cams = len(ds.meta.video_keys)
    ds[order[0]]  # opens the files (torchcodec keeps its decoders in a cache)
    t0 = time.perf_counter()
    for i in order:
        ds[i]
    return len(order) * cams / (time.perf_counter() - t0)


def main() -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root")
    p.add_argument("--items", type=int, default=120)
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    sets = {b: LeRobotDataset("local/bench", root=a.root, video_backend=b) for b in ("pyav", "torchcodec")}
    ds = sets["pyav"]
    n = min(a.items, ds.num_frames)
    shuffled = torch.randperm(ds.num_frames, generator=torch.Generator().manual_seed(0))[:n].tolist()
    start = max(0, ds.num_frames // 2 - n // 2)
    orders = {"shuffled": shuffled, "sequential": list(range(start, start + n))}
    cams = ds.meta.video_keys
    shape = ds.meta.features[cams[0]]["shape"]
    print(f"{ds.num_frames} frames, cameras {cams} at {shape}, {n} items per timing")
    rates = {(b, o): [] for b in sets for o in orders}
    for _ in range(a.rounds):
        for o, order in orders.items():
            for b, d in sets.items():
                rates[(b, o)].append(_rate(d, order))
    for (b, o), r in rates.items():
        med = sorted(r)[len(r) // 2]
        print(f"{b:>10} {o:>10}: {' '.join(f'{x:7.1f}' for x in r)} camera frames/s (median {med:.1f})")


if __name__ == "__main__":
    main()
