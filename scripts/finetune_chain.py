#!/usr/bin/env python
"""pi0.5-FC in simulation, end to end, with the real LeRobot CLIs:

  1. lerobot-eval     the base policy, autonomous (new seeds)
  2. lerobot-eval     the base policy steered by the simulated operator (--policy.key_source),
                      same seeds (--no-steered-evals skips this and step 7)
  3. record          steered episodes: the flowcontrol_keyboard teleop runs the base policy and a
                      simulated operator (knows the goal, reacts with a delay) presses the keys;
                      through `lerobot-flowcontrol record-sim` (lerobot-record's own record(),
                      faster than real time) or, with --recorder lerobot-record, the real-time CLI
  4. select-successful keep the successful episodes, with the base policy's normalisation stats
  5. lerobot-flowcontrol train (= lerobot-train + in-memory reader) fine-tunes the base on them
  6. lerobot-eval     the fine-tuned policy, autonomous, on the same seeds as step 1
  7. lerobot-eval     the fine-tuned policy steered by the operator, same seeds

    python scripts/finetune_chain.py                        # marker_bowl, the shipped base policy
    python scripts/finetune_chain.py --task two_block --target left --policy pi05_two_block \
        --finetune-config configs/pi05_fc_finetune.json    # pi0.5-FC on the shipped small pi0.5
    python scripts/finetune_chain.py --smoke                # a few episodes and steps (CI)

A base policy with cameras gets them in every stage, at its own image size. ``--target`` (two_block)
is the intent: the operator steers to that block and success counts only that block.

Writes ``summary.json`` and ``summary.png`` to --out and prints a table. lerobot-record runs in
real time (15 Hz): recording N episodes takes about N x --episode-time-s seconds; record-sim as
long as the policy and the simulation take.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from lerobot_flowcontrol.embodiment import PANDA

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _run(cmd: list[str], log: Path, desc: str) -> None:
    t0 = time.time()
    print(f"  $ {' '.join(cmd[:1] + [c for c in cmd[1:] if len(c) < 120])}", flush=True)
    env = dict(os.environ, HF_HUB_OFFLINE="1", PYTHONUNBUFFERED="1")
    env.setdefault("MUJOCO_GL", "egl")
    # One torch thread: a 1 M-parameter policy gains nothing from more, and the real-time record
    # loop must not spin-wait against other work on a small machine.
    env.setdefault("OMP_NUM_THREADS", "1")
    with log.open("w") as fh:
        p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
        while p.poll() is None:
            time.sleep(2.0)
            print(f"\r  {desc}: {time.time() - t0:5.0f} s (log: {log})", end="", flush=True)
    print(f"\r  {desc}: done in {time.time() - t0:.0f} s{' ' * 40}")
    if p.returncode != 0:
        tail = log.read_text()[-3000:]
        raise SystemExit(f"{desc} failed (exit {p.returncode}); last lines of {log}:\n{tail}")


def policy_cameras(policy: str) -> tuple[list[str], int | None]:
    """The base policy's cameras (from its config.json) and their size: each stage renders them."""
    feats = json.loads((Path(policy) / "config.json").read_text()).get("input_features", {})
    cams = [k.removeprefix("observation.images.") for k in feats if k.startswith("observation.images.")]
    sizes = {tuple(feats[f"observation.images.{c}"]["shape"][1:]) for c in cams}
    if len(sizes) > 1 or any(h != w for h, w in sizes):
        raise SystemExit(f"the policy's cameras {cams} must share one square size, not {sorted(sizes)}")
    return cams, (sizes.pop()[0] if sizes else None)


def evaluate(
    policy: str,
    task: str,
    episodes: int,
    seed: int,
    out: Path,
    log: Path,
    desc: str,
    target: str | None = None,
    key_source: str | None = None,
) -> dict:
    if out.exists():
        shutil.rmtree(out)
    cams, size = policy_cameras(policy)
    env = [f"--env.target={target}"] if target else []
    env += (
        [f"--env.cameras=[{','.join(cams)}]", f"--env.image_size={size}"]
        if cams
        else ["--env.obs_images=false"]
    )
    # One key source watches one env: a steered run is one env at a time.
    steer = [f"--policy.key_source={key_source}"] if key_source else []
    batch = 1 if key_source else min(episodes, 10)
    _run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={policy}",
            "--env.type=flowcontrol_panda",
            f"--env.task={task}",
            *env,
            *steer,
            f"--eval.n_episodes={episodes}",
            f"--eval.batch_size={batch}",
            "--policy.device=cpu",
            f"--seed={seed}",
            f"--output_dir={out}",
        ],
        log,
        desc,
    )
    info = json.loads((out / "eval_info.json").read_text())
    o = info["overall"]
    return {"episodes": int(o["n_episodes"]), "success_pct": float(o["pc_success"])}


def plot_summary(summary: dict, rows: list[tuple[str, str]], goal: str, path: Path) -> None:
    """One bar per row. Bars sit at positions, not at their labels: two rows may read alike (the
    steered base measured by lerobot-eval and by the recording) and must not share a bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [label.replace(" (", "\n(").replace(", ", ",\n").replace(" on ", "\non ") for label, _ in rows]
    fig, ax = plt.subplots(figsize=(1.8 * len(rows) + 1, 3.6))
    ax.bar(
        range(len(rows)),
        [summary[key]["success_pct"] for _, key in rows],
        color=["#999", "#4a8", "#6b9", "#47c", "#2a6"][: len(rows)],
    )
    ax.set_xticks(range(len(rows)), labels)
    ax.set_ylabel("success %")
    ax.set_ylim(0, 105)
    ax.tick_params(axis="x", labelsize=7)
    ax.set_title(f"{goal}: fine-tuning on successful steered episodes", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--task", default="marker_bowl", choices=["marker_bowl", "cup_stack", "two_block", "five_block"]
    )
    p.add_argument(
        "--policy",
        default=None,
        help="base policy: a shipped checkpoint's name or a directory (default: the shipped one for --task)",
    )
    p.add_argument(
        "--target",
        default=None,
        choices=["left", "right"],
        help="two_block: the intended block (the operator's goal and the only success; default: any)",
    )
    p.add_argument("--eval-episodes", type=int, default=50)
    p.add_argument("--eval-seed", type=int, default=300000, help="first env seed of both evaluations")
    p.add_argument("--record-episodes", type=int, default=80, help="steered episodes to record")
    p.add_argument("--record-seed", type=int, default=400000)
    p.add_argument("--episode-time-s", type=float, default=14.0)
    p.add_argument(
        "--recorder",
        choices=["record-sim", "lerobot-record"],
        default="record-sim",
        help="record-sim: lerobot-record's record() faster than real time (the same features and "
        "labels); lerobot-record: the real-time CLI (default: record-sim)",
    )
    p.add_argument(
        "--end-after-success-s",
        type=float,
        default=None,
        help="record-sim: end an episode this long after the sim's success test passes, as a person "
        "pressing the right arrow would (default: every episode runs --episode-time-s)",
    )
    p.add_argument("--operator", default="average", help="simulated operator skill: expert, average, novice")
    p.add_argument(
        "--key-source",
        default=None,
        help="who presses the keys in the recording and the steered evaluations, as --teleop.key_source "
        "takes it, e.g. scripted:left_arrow@0-1 (a 1 s press at the start, the paper's user protocol); "
        "default: the simulated operator (--operator, --target), seeded per stage",
    )
    p.add_argument("--finetune-config", default=str(ROOT / "configs" / "smallflow_fc_finetune.json"))
    p.add_argument("--finetune-steps", type=int, default=None, help="override the config's steps")
    p.add_argument("--finetune-lr", type=float, default=None, help="override the config's peak learning rate")
    p.add_argument(
        "--no-steered-evals",
        action="store_true",
        help="skip the operator-steered evaluations of the base and the fine-tuned policy",
    )
    p.add_argument("--out", default="outputs/finetune_chain")
    p.add_argument("--smoke", action="store_true", help="tiny counts: checks the chain works (CI)")
    a = p.parse_args()
    if a.smoke:
        a.eval_episodes, a.record_episodes, a.finetune_steps = 1, 3, a.finetune_steps or 4
        if a.recorder == "record-sim" and a.end_after_success_s is None:
            a.end_after_success_s = 0.5  # a successful recording need not run out its time
    out = Path(a.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    from lerobot_flowcontrol.checkpoints import checkpoint_path, policy_path
    from lerobot_flowcontrol.data.steer_log import EPISODES_FILE

    if a.target and a.task != "two_block":
        p.error("--target is two_block's")
    if a.end_after_success_s is not None:
        # Before the evaluations run: a bad value must not cost them.
        if a.recorder != "record-sim":
            p.error("--end-after-success-s is record-sim's (lerobot-record ends an episode at its time)")
        if not a.end_after_success_s > 0:
            p.error(f"--end-after-success-s takes seconds > 0, got {a.end_after_success_s}")
    a.policy = policy_path(a.policy) if a.policy else str(checkpoint_path(a.task))
    summary: dict = {
        "task": a.task,
        "target": a.target,
        "base_policy": a.policy,
        "operator": a.operator,
        "key_source": a.key_source,
        "recorder": a.recorder,
        "end_after_success_s": a.end_after_success_s,
    }
    steered = not a.no_steered_evals
    stages = 7 if steered else 5
    stage = iter(range(1, stages + 1))
    t_start = time.time()
    operator = f"operator:{a.operator}" + (f",target={a.target}" if a.target else "")
    steerer = f"{a.operator} operator" if a.key_source is None else a.key_source

    def keys(seed: int) -> str:
        """The key source of a steered stage: the operator seeded for it, or --key-source as given."""
        return f"{operator},seed={seed}" if a.key_source is None else a.key_source

    cams, size = policy_cameras(a.policy)

    def eval_stage(key: str, policy: str, what: str, name: str, steer: bool = False) -> None:
        """One evaluation on the shared seeds; ``steer``: the operator (or --key-source) presses the keys."""
        how = f"+ flow control ({steerer}, same seeds)" if steer else "autonomous"
        print(
            f"[{next(stage)}/{stages}] {what} policy, {how} ({a.eval_episodes} episodes, seeds {a.eval_seed}+)"
        )
        summary[key] = evaluate(
            policy,
            a.task,
            a.eval_episodes,
            a.eval_seed,
            out / f"eval_{name}",
            out / f"eval_{name}.log",
            f"lerobot-eval {what}" + (" + flow control" if steer else ""),
            target=a.target,
            key_source=keys(a.eval_seed) if steer else None,
        )
        print(f"      success {summary[key]['success_pct']:.0f}%")

    eval_stage("base", a.policy, "base", "base")
    if steered:
        eval_stage("base_steered", a.policy, "base", "base_fc", steer=True)

    rec = out / "recorded"
    if rec.exists():
        shutil.rmtree(rec)
    print(
        f"[{next(stage)}/{stages}] recording {a.record_episodes} steered episodes with {a.recorder} "
        f"(keys: {steerer})"
    )
    # Frames stored as images: small, exact (no video codec between record and fine-tune), and
    # read by the in-memory reader.
    robot_cams = (
        [f"--robot.camera_names=[{','.join(cams)}]", f"--robot.image_size={size}", "--dataset.video=false"]
        if cams
        else ["--robot.camera_names=[]"]
    )
    # record-sim is lerobot-record's own record() with a loop that counts frames instead of keeping
    # the clock: the same dataset, as fast as the policy acts (cup episodes run up to 2 minutes).
    recorder = [str(BIN / "lerobot-record")]
    if a.recorder == "record-sim":
        recorder = [str(BIN / "lerobot-flowcontrol"), "record-sim"]
        if a.end_after_success_s is not None:
            recorder.append(f"--end_after_success_s={a.end_after_success_s}")
    _run(
        [
            *recorder,
            "--robot.type=flowcontrol_panda_sim",
            f"--robot.task={a.task}",
            *robot_cams,
            f"--robot.seed={a.record_seed}",
            *([f"--robot.target={a.target}"] if a.target else []),  # the label: the intended block
            "--teleop.type=flowcontrol_keyboard",
            f"--teleop.policy_path={a.policy}",
            f"--teleop.key_source={keys(a.record_seed)}",
            "--dataset.repo_id=local/flowcontrol_steered",
            f"--dataset.root={rec}",
            f"--dataset.num_episodes={a.record_episodes}",
            f"--dataset.episode_time_s={a.episode_time_s}",
            "--dataset.reset_time_s=0",
            "--dataset.single_task=flow control",
            "--dataset.push_to_hub=false",
            "--play_sounds=false",
            f"--dataset.fps={PANDA.control_hz}",
            "--display_data=false",
        ],
        out / "record.log",
        a.recorder,
    )
    recs = [json.loads(x) for x in (rec / EPISODES_FILE).read_text().splitlines() if x.strip()]
    ok = [r for r in recs if r["success"]]
    summary["recorded"] = {
        "episodes": len(recs),
        "successful": len(ok),
        "success_pct": 100.0 * len(ok) / max(len(recs), 1),
        "steered_frames": sum(r.get("steered_frames", 0) for r in recs),
        "label_sources": sorted({r["label_source"] for r in recs}),
    }
    print(f"      {len(ok)}/{len(recs)} successful")

    sel = out / "successful"
    print(f"[{next(stage)}/{stages}] selecting the successful episodes (base policy's normalisation)")
    _run(
        [
            str(BIN / "lerobot-flowcontrol"),
            "select-successful",
            str(rec),
            str(sel),
            "--base-policy",
            a.policy,
            "--overwrite",
        ],
        out / "select.log",
        "select-successful",
    )
    summary["selected"] = json.loads((sel / "meta" / "flowcontrol_selection.json").read_text())

    ft_dir = out / "finetune"
    if ft_dir.exists():
        shutil.rmtree(ft_dir)
    print(f"[{next(stage)}/{stages}] fine-tuning ({a.finetune_config})")
    cmd = [
        str(BIN / "lerobot-flowcontrol"),
        "train",
        f"--config_path={a.finetune_config}",
        f"--policy.path={a.policy}",
        "--dataset.repo_id=local/flowcontrol_successful",
        f"--dataset.root={sel}",
        f"--output_dir={ft_dir}",
        "--num_workers=0",  # the in-memory reader serves frames faster than worker processes start
    ]
    if a.finetune_steps:
        cmd += [f"--steps={a.finetune_steps}", f"--save_freq={a.finetune_steps}"]
    if a.finetune_lr:
        cmd += [f"--policy.optimizer_lr={a.finetune_lr}", f"--policy.scheduler_decay_lr={a.finetune_lr / 10}"]
    _run(cmd, out / "finetune.log", "fine-tune")
    ft = ft_dir / "checkpoints" / "last" / "pretrained_model"
    summary["finetuned_policy"] = str(ft)

    eval_stage("finetuned", str(ft), "fine-tuned", "ft")
    if steered:
        eval_stage("finetuned_steered", str(ft), "fine-tuned", "ft_fc", steer=True)
    summary["minutes"] = (time.time() - t_start) / 60
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    rows = [("base, autonomous", "base")]
    if steered:
        rows.append((f"base + flow control ({steerer}, lerobot-eval)", "base_steered"))
    rows.append((f"base + flow control ({steerer}, {a.recorder})", "recorded"))
    rows.append((f"fine-tuned on {summary['selected']['successful']} successful, autonomous", "finetuned"))
    if steered:
        rows.append(("fine-tuned + flow control", "finetuned_steered"))
    goal = f"{a.task}, success = {a.target} block placed" if a.target else a.task
    print(f"\n| {goal} | episodes | success |\n|---|---|---|")
    for label, key in rows:
        print(f"| {label} | {summary[key]['episodes']} | {summary[key]['success_pct']:.0f}% |")
    try:
        plot_summary(summary, rows, goal, out / "summary.png")
    except Exception as e:  # a missing plot must not lose the numbers
        print(f"(plot skipped: {e})")
    print(f"\nwrote {out / 'summary.json'} and {out / 'summary.png'} ({summary['minutes']:.1f} min)")


if __name__ == "__main__":
    main()
