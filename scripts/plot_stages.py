#!/usr/bin/env python
"""The loss and learning-rate curve of a run trained in stages (``scripts/train_in_stages.py``),
with a dotted line where each stage ended.

    python scripts/plot_stages.py training/pi05_two_block --out docs/figures/pi05_long_run_loss.png \\
        --reference-loss 0.090 --reference-label "shipped run's final loss (6000 steps, batch 32)"
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from train_in_stages import total_steps  # this folder's: the run's schedule, as the stages read it


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="the run's folder: run.json, loss.csv and manifest.json")
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    p.add_argument("--reference-loss", type=float, default=None, help="a loss to draw as a dashed line")
    p.add_argument("--reference-label", default="reference loss")
    args = p.parse_args()
    for name in ("run.json", "loss.csv", "manifest.json"):
        if not (args.run / name).is_file():
            raise SystemExit(f"error: {args.run / name} not found: give the run folder a stage has written")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(args.run / "loss.csv") as f:
        rows = list(csv.DictReader(f))
    steps = [int(r["step"]) for r in rows]
    manifest = json.loads((args.run / "manifest.json").read_text())
    stages = manifest.get("stages", [])
    run = json.loads((args.run / "run.json").read_text())
    last = max(steps[-1], total_steps(run) or 0)
    fig, ax = plt.subplots(figsize=(8.2, 3.8))
    ax.semilogy(steps, [float(r["loss"]) for r in rows], color="C0", label="loss (as logged)")
    if args.reference_loss is not None:
        ax.axhline(args.reference_loss, color="gray", ls="--", lw=0.8, label=args.reference_label)
    for stage in stages:
        ax.axvline(stage["steps"][1], color="k", ls=":", lw=0.8)
    ax.set_xlim(0, last)
    ax.set_xlabel("step")
    ax.set_ylabel("flow-matching loss")
    lr = ax.twinx()
    lr.plot(steps, [float(r["lr"]) for r in rows], color="C1", lw=0.9, label="learning rate")
    lr.set_ylabel("learning rate")
    lines = ax.get_legend_handles_labels()
    more = lr.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], fontsize=8, loc="upper right")
    ax.set_title(f"{args.run.name}: {len(stages)} stages, each ends at a dotted line")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out} ({len(rows)} logged steps, step {manifest.get('step')})")


if __name__ == "__main__":
    main()
