#!/usr/bin/env python
"""A training run longer than one sitting, in stages: each stage resumes the run exactly where the
last one stopped, on this machine or a fresh one.

A run is a folder under ``training/`` holding ``run.json``, written once by hand:

    {"data": [["lerobot-flowcontrol", "make-demos", ...], ...],   # seeded commands, run in order
     "data_outputs": ["data/base", ...],                           # what they write (cleared first)
     "dataset": "data/two_block_cams",                             # what the trainer reads
     "train": ["--config_path=configs/...", "--steps=...", ...],   # lerobot-flowcontrol train's args
     "output_dir": "outputs/train/<run>"}

and what the stages write beside it: ``manifest.json`` (the step reached, the data's hashes, the
LeRobot / torch / MuJoCo versions, one row per stage: steps, minutes, CPU hours), ``loss.csv``
(the trainer's logged loss and learning rate), and ``checkpoint/`` (the last checkpoint's
``pretrained_model/`` in float32 and its ``training_state/``: optimizer, scheduler, RNG, step), which
is what makes the next stage continue the curve of an unbroken run (LeRobot's ``--resume``).

    python scripts/train_in_stages.py training/pi05_two_block --budget-min 150

A stage regenerates the data when it is missing, checks its hashes against the manifest and stops
before training if anything differs (another MuJoCo or Mesa can render other pixels). It stops the
trainer right after the last checkpoint that fits in the budget (data preparation included), so
nothing runs on after it; a trainer that fails on its own fails the stage, and nothing is recorded.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
LOG_LINE = re.compile(r"step:(\S+) .*?loss:(\S+) .*?lr:(\S+)")
GRACE_S = 600.0  # past the deadline, how long a checkpoint may still take


def _exe(argv: list[str]) -> list[str]:
    """Run the venv's console scripts even when the venv is not activated."""
    first = BIN / argv[0]
    return [str(first), *argv[1:]] if first.exists() else argv


def dataset_hashes(root: Path) -> dict[str, str]:
    """sha256 of a LeRobotDataset's numbers and, apart, of its images.

    Parquet bytes depend on the writer's version; the values do not. Images stored in the parquet
    files are hashed as decoded pixels, so a re-encode with the same pixels matches and a re-render
    that moved a pixel does not; video files are hashed as their bytes (the encoder's version counts).
    """
    import numpy as np
    import pyarrow.parquet as pq
    from PIL import Image

    numbers, images = hashlib.sha256(), hashlib.sha256()
    files = sorted((root / "data").rglob("*.parquet"))
    if not files:
        raise SystemExit(f"error: no data files under {root / 'data'}; is {root} a LeRobotDataset?")
    for path in files:
        table = pq.read_table(path)
        for name in sorted(table.column_names):
            column = table.column(name).to_pylist()
            if column and isinstance(column[0], dict) and "bytes" in column[0]:
                for cell in column:
                    images.update(np.asarray(Image.open(io.BytesIO(cell["bytes"]))).tobytes())
            else:
                numbers.update(name.encode())
                numbers.update(np.asarray(column, dtype=np.float64).tobytes())
    for video in sorted((root / "videos").rglob("*.mp4")):
        images.update(video.read_bytes())
    return {"numbers": numbers.hexdigest(), "images": images.hexdigest()}


def versions() -> dict[str, str]:
    from importlib.metadata import version

    return {name: version(name) for name in ("lerobot", "torch", "mujoco", "numpy")}


def prepare_data(run: dict, manifest: dict) -> dict[str, str]:
    dataset = REPO / run["dataset"]
    if not (dataset / "meta" / "info.json").exists():
        for path in run.get("data_outputs", []):  # a build that stopped half-way is made again
            shutil.rmtree(REPO / path, ignore_errors=True)
        for argv in run["data"]:
            print("data:", " ".join(argv), flush=True)
            subprocess.run(_exe(argv), cwd=REPO, check=True)
    hashes = dataset_hashes(dataset)
    recorded = manifest.get("data_sha256")
    if recorded and recorded != hashes:
        which = [k for k in hashes if recorded.get(k) != hashes[k]]
        raise SystemExit(
            f"error: the regenerated data in {dataset} differs from the run's ({', '.join(which)}): "
            f"recorded {recorded}, now {hashes}. The run was trained on other data; resuming on this "
            f"would not continue it. Versions then: {manifest.get('versions')}, now: {versions()}. "
            "Regenerate on a machine with the recorded versions, or start a new run."
        )
    return hashes


def restore_checkpoint(run_dir: Path, out: Path) -> Path | None:
    """Put the committed checkpoint where LeRobot's --resume expects it; return its config path."""
    saved = run_dir / "checkpoint"
    if not saved.exists():
        return None
    step = json.loads((saved / "training_state" / "training_step.json").read_text())["step"]
    target = out / "checkpoints" / f"{step:06d}"
    if not target.exists():
        shutil.copytree(saved, target)
    last = out / "checkpoints" / "last"
    if last.is_symlink() or last.exists():
        last.unlink()
    last.symlink_to(target.name)
    return target / "pretrained_model" / "train_config.json"


def latest_checkpoint(out: Path) -> Path | None:
    last = out / "checkpoints" / "last"
    return last.resolve() if last.exists() else None


def train_stage(
    run: dict, run_dir: Path, deadline: float, log_path: Path, until_step: int | None = None
) -> tuple[int, float, bool]:
    """Run the trainer until the last checkpoint that lands before ``deadline`` (monotonic time),
    or the first at ``until_step`` or later; return (rc, CPU seconds, whether this stopped it)."""
    out = REPO / run["output_dir"]
    resume_config = restore_checkpoint(run_dir, out)
    if resume_config is not None:
        args = [f"--config_path={resume_config}", "--resume=true"]
    else:
        if out.exists():
            raise SystemExit(
                f"error: {out} exists but {run_dir}/checkpoint does not; remove {out} to start over"
            )
        args = list(run["train"]) + [f"--output_dir={run['output_dir']}"]
    cmd = _exe(["lerobot-flowcontrol", "train", *args])
    print("train:", " ".join(cmd), flush=True)
    start = time.monotonic()
    seen = latest_checkpoint(out)
    seen_at = start
    stopped = False
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            while proc.poll() is None:
                time.sleep(1)
                now = time.monotonic()
                now_ckpt = latest_checkpoint(out)
                if now_ckpt is not None and now_ckpt != seen:
                    interval, seen, seen_at = now - seen_at, now_ckpt, now
                    print(f"checkpoint {now_ckpt.name} after {(now - start) / 60:.1f} min", flush=True)
                    # The next checkpoint would land after the deadline: stop here, on a saved state.
                    if now + interval > deadline or (
                        until_step is not None and int(now_ckpt.name) >= until_step
                    ):
                        stopped = True
                        break
                elif now > deadline + GRACE_S:
                    # No checkpoint came in time: stop anyway; LeRobot moves `last` only once a
                    # checkpoint is whole, so the stage ends on the one before.
                    print("deadline passed without a new checkpoint: stopping at the last one", flush=True)
                    stopped = True
                    break
        finally:
            if proc.poll() is None:
                _stop(proc)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return proc.returncode, cpu, stopped


def _stop(proc: subprocess.Popen) -> None:
    # SIGTERM, not SIGINT: a stage started in the background by a shell (`... &`) has SIGINT
    # ignored, and the trainer inherits that. Nothing is lost: `last` names a whole checkpoint.
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def save_stage(run: dict, run_dir: Path, log_path: Path, first_step: int) -> int:
    out = REPO / run["output_dir"]
    ckpt = latest_checkpoint(out)
    if ckpt is None:
        raise SystemExit(f"error: the trainer saved no checkpoint under {out}; see {log_path}")
    saved = run_dir / "checkpoint"
    tmp = run_dir / "checkpoint.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(ckpt, tmp)
    shutil.rmtree(saved, ignore_errors=True)
    tmp.rename(saved)
    step = json.loads((saved / "training_state" / "training_step.json").read_text())["step"]
    rows = {}
    loss_csv = run_dir / "loss.csv"
    if loss_csv.exists():
        with open(loss_csv) as f:
            rows = {int(r["step"]): r for r in csv.DictReader(f)}
    # LeRobot logs the step rounded ("1K" for 1000-1499); the i-th log line of a stage that began
    # at step s0 is at s0 + (i + 1) * log_freq.
    log_freq = json.loads((saved / "pretrained_model" / "train_config.json").read_text())["log_freq"]
    logged = [m for m in map(LOG_LINE.search, log_path.read_text(errors="replace").splitlines()) if m]
    for i, m in enumerate(logged):
        s = first_step + (i + 1) * log_freq
        if s <= step:
            rows[s] = {"step": s, "loss": float(m.group(2)), "lr": float(m.group(3))}
    with open(loss_csv, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["step", "loss", "lr"])
        writer.writeheader()
        writer.writerows(rows[s] for s in sorted(rows))
    return step


def total_steps(run: dict) -> int | None:
    """The run's ``--steps`` (its whole schedule), or None when run.json leaves it to the config."""
    for arg in run["train"]:
        if arg.startswith("--steps="):
            return int(arg.split("=", 1)[1])
    return None


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("run_dir", type=Path, help="the run's folder (holds run.json)")
    parser.add_argument("--budget-min", type=float, default=150.0, help="this stage's wall-clock budget")
    parser.add_argument(
        "--until-step", type=int, default=None, help="stop at the first checkpoint at or after this step"
    )
    parser.add_argument("--data-only", action="store_true", help="regenerate and hash the data, do not train")
    args = parser.parse_args()
    run_dir = args.run_dir.resolve()
    deadline = time.monotonic() + args.budget_min * 60  # data preparation counts
    run = json.loads((run_dir / "run.json").read_text())
    manifest_path = run_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {"stages": []}
    if manifest.get("versions") and manifest["versions"] != versions():
        print(f"warning: versions differ from the run's: {manifest['versions']} -> {versions()}", flush=True)
    hashes = prepare_data(run, manifest)
    manifest.update(data=run["data"], dataset=run["dataset"], data_sha256=hashes)
    manifest.setdefault("versions", versions())
    if args.data_only:
        manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
        print(f"data ok: {hashes}")
        return
    started = datetime.now(UTC)
    first_step = manifest.get("step", 0)
    total = total_steps(run)
    if total is not None and first_step >= total:
        raise SystemExit(f"the run is complete: step {first_step} of {total}; ship its checkpoint")
    out = REPO / run["output_dir"]
    log_path = out.parent / f"{out.name}-stage{len(manifest['stages']) + 1}.log"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    rc, cpu, stopped = train_stage(run, run_dir, deadline, log_path, args.until_step)
    if rc != 0 and not stopped:
        raise SystemExit(f"error: the trainer failed (exit {rc}); nothing was recorded. See {log_path}")
    step = save_stage(run, run_dir, log_path, first_step)
    manifest["step"] = step
    manifest["stages"].append(
        {
            "started": started.isoformat(timespec="seconds"),
            "minutes": round((datetime.now(UTC) - started).total_seconds() / 60, 1),
            "steps": [first_step, step],
            "cpu_hours": round(cpu / 3600, 2),
            "threads": os.environ.get("OMP_NUM_THREADS", "all"),
            "trainer_rc": rc,
            "versions": versions(),
        }
    )
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    print(f"stage saved: step {step}, {cpu / 3600:.2f} CPU h; commit {args.run_dir}")


if __name__ == "__main__":
    main()
