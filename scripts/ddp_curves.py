"""Loss curves of one process against two on the same data and effective batch.

The one-process run trains with ``--batch_size=2B`` through ``lerobot-flowcontrol train``; the
two-process run with ``--batch_size=B`` under ``torchrun --standalone --nproc_per_node 2``
(accelerate's MULTI_CPU with gloo: LeRobot's own multi-GPU path, on CPUs). Both start from the same
seed and draw from the same sampler permutation (accelerate hands each rank its own half of every
batch). Writes ``curves.json`` and ``curves.png`` under ``--out`` and prints the table.

    python scripts/ddp_curves.py --dataset-root data/two_block --out runs/ddp_smallflow \
        --steps 600 --batch-size 64 -- --policy.type=smallflow_fc
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent
LOSS = re.compile(r"ot_train\.py:\d+ step:\S+ .*? loss:([0-9.]+)")


def run(label: str, cmd: list[str], out: Path, threads: int) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), HF_HUB_OFFLINE="1", MUJOCO_GL="egl")
    log = out / f"{label}.log"
    shutil.rmtree(out / label, ignore_errors=True)
    print(f"[{label}] {' '.join(cmd)}", flush=True)
    start = time.perf_counter()
    with log.open("w") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
    wall = time.perf_counter() - start
    text = log.read_text(errors="replace")
    if rc != 0:
        sys.exit(f"[{label}] failed with exit code {rc}; see {log}")
    effective = re.search(r"Effective batch size: (\d+) x (\d+) = (\d+)", text)
    return {
        "losses": [float(x) for x in LOSS.findall(text)],
        "wall_s": round(wall, 1),
        "effective_batch": effective.group(0) if effective else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--dataset-root", required=True)
    parser.add_argument("--repo-id", default="local/ddp_curves")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--batch-size", type=int, default=32, help="per process in the two-process run")
    parser.add_argument("--log-freq", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("train_args", nargs="*", help="after --: the policy's lerobot-train flags")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    common = [
        f"--dataset.repo_id={args.repo_id}",
        f"--dataset.root={args.dataset_root}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        f"--steps={args.steps}",
        f"--save_freq={args.steps}",
        f"--log_freq={args.log_freq}",
        f"--seed={args.seed}",
        "--num_workers=0",
        "--trackio.enable=false",
        *args.train_args,
    ]
    train = [str(BIN / "lerobot-flowcontrol"), "train"]
    torchrun = [str(BIN / "torchrun"), "--standalone", "--nproc_per_node", "2", "--no-python"]
    results = {
        "1 process": run(
            "one",
            train + common + [f"--batch_size={2 * args.batch_size}", f"--output_dir={args.out / 'one'}"],
            args.out,
            threads=2,
        ),
        "2 processes": run(
            "two",
            torchrun
            + train
            + common
            + [f"--batch_size={args.batch_size}", f"--output_dir={args.out / 'two'}"],
            args.out,
            threads=1,
        ),
    }
    steps = [args.log_freq * (i + 1) for i in range(len(results["1 process"]["losses"]))]
    (args.out / "curves.json").write_text(
        json.dumps({"steps": steps, **results, "args": sys.argv[1:]}, indent=1)
    )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for label, r in results.items():
        ax.plot(
            steps[: len(r["losses"])],
            r["losses"],
            label=f"{label} ({r['effective_batch']}, {r['wall_s']:.0f} s)",
        )
    ax.set_xlabel("step")
    ax.set_ylabel("training loss")
    ax.set_yscale("log")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out / "curves.png", dpi=120)

    print(f"{'step':>6} {'1 process':>10} {'2 processes':>12}")
    one, two = results["1 process"]["losses"], results["2 processes"]["losses"]
    for i in range(0, len(steps), max(1, len(steps) // 10)):
        print(f"{steps[i]:>6} {one[i]:>10.4f} {two[i] if i < len(two) else float('nan'):>12.4f}")
    tail = max(1, len(one) // 5)
    print(
        f"mean of the last {tail} logged losses: 1 process {sum(one[-tail:]) / tail:.4f}, "
        f"2 processes {sum(two[-tail:]) / tail:.4f}; wall {results['1 process']['wall_s']} s vs "
        f"{results['2 processes']['wall_s']} s; plot {args.out / 'curves.png'}"
    )


if __name__ == "__main__":
    main()
