#!/usr/bin/env python
"""pi0.5-FC in simulation, end to end, with the real LeRobot CLIs:

  1. lerobot-eval     the base policy, autonomous (new seeds)
  2. lerobot-record   steered episodes: the flowcontrol_keyboard teleop runs the base policy and a
                      simulated operator (knows the goal, reacts with a delay) presses the keys
  3. select-successful keep the successful episodes, with the base policy's normalisation stats
  4. lerobot-flowcontrol train (= lerobot-train + in-memory reader) fine-tunes the base on them
  5. lerobot-eval     the fine-tuned policy, autonomous, on the same seeds as step 1

    python scripts/finetune_chain.py                        # marker_bowl, the shipped base policy
    python scripts/finetune_chain.py --smoke                # a few episodes and steps (CI)

Writes ``summary.json`` and ``summary.png`` to --out and prints a table. lerobot-record runs in
real time (15 Hz): recording N episodes takes about N x --episode-time-s seconds.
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


def evaluate(policy: str, task: str, episodes: int, seed: int, out: Path, log: Path, desc: str) -> dict:
    if out.exists():
        shutil.rmtree(out)
    _run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={policy}",
            "--env.type=flowcontrol_panda",
            f"--env.task={task}",
            "--env.obs_images=false",
            f"--eval.n_episodes={episodes}",
            f"--eval.batch_size={min(episodes, 10)}",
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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--task", default="marker_bowl", choices=["marker_bowl", "cup_stack", "two_block", "five_block"]
    )
    p.add_argument(
        "--policy", default=None, help="base smallflow_fc checkpoint (default: the shipped one for --task)"
    )
    p.add_argument("--eval-episodes", type=int, default=50)
    p.add_argument("--eval-seed", type=int, default=300000, help="first env seed of both evaluations")
    p.add_argument("--record-episodes", type=int, default=80, help="steered episodes to record")
    p.add_argument("--record-seed", type=int, default=400000)
    p.add_argument("--episode-time-s", type=float, default=14.0)
    p.add_argument("--operator", default="average", help="simulated operator skill: expert, average, novice")
    p.add_argument("--finetune-config", default=str(ROOT / "configs" / "smallflow_fc_finetune.json"))
    p.add_argument("--finetune-steps", type=int, default=None, help="override the config's steps")
    p.add_argument("--out", default="outputs/finetune_chain")
    p.add_argument("--smoke", action="store_true", help="tiny counts: checks the chain works (CI)")
    a = p.parse_args()
    if a.smoke:
        a.eval_episodes, a.record_episodes, a.finetune_steps = 2, 3, a.finetune_steps or 4
    out = Path(a.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    from lerobot_flowcontrol.data.steer_log import EPISODES_FILE

    if a.policy is None:
        from lerobot_flowcontrol.checkpoints import checkpoint_path

        a.policy = str(checkpoint_path(a.task))
    summary: dict = {"task": a.task, "base_policy": a.policy, "operator": a.operator}
    stages = 5
    t_start = time.time()

    print(f"[1/{stages}] base policy, autonomous ({a.eval_episodes} episodes, seeds {a.eval_seed}+)")
    summary["base"] = evaluate(
        a.policy,
        a.task,
        a.eval_episodes,
        a.eval_seed,
        out / "eval_base",
        out / "eval_base.log",
        "lerobot-eval base",
    )
    print(f"      success {summary['base']['success_pct']:.0f}%")

    rec = out / "recorded"
    if rec.exists():
        shutil.rmtree(rec)
    print(
        f"[2/{stages}] recording {a.record_episodes} steered episodes with lerobot-record (operator: {a.operator})"
    )
    _run(
        [
            str(BIN / "lerobot-record"),
            "--robot.type=flowcontrol_panda_sim",
            f"--robot.task={a.task}",
            "--robot.camera_names=[]",
            f"--robot.seed={a.record_seed}",
            "--teleop.type=flowcontrol_keyboard",
            f"--teleop.policy_path={a.policy}",
            f"--teleop.key_source=operator:{a.operator},seed={a.record_seed}",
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
        "lerobot-record",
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
    print(f"[3/{stages}] selecting the successful episodes (base policy's normalisation)")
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
    print(f"[4/{stages}] fine-tuning ({a.finetune_config})")
    cmd = [
        str(BIN / "lerobot-flowcontrol"),
        "train",
        f"--config_path={a.finetune_config}",
        f"--policy.path={a.policy}",
        "--dataset.repo_id=local/flowcontrol_successful",
        f"--dataset.root={sel}",
        f"--output_dir={ft_dir}",
    ]
    if a.finetune_steps:
        cmd += [f"--steps={a.finetune_steps}", f"--save_freq={a.finetune_steps}"]
    _run(cmd, out / "finetune.log", "fine-tune")
    ft = ft_dir / "checkpoints" / "last" / "pretrained_model"
    summary["finetuned_policy"] = str(ft)

    print(f"[5/{stages}] fine-tuned policy, autonomous (same seeds as step 1)")
    summary["finetuned"] = evaluate(
        str(ft),
        a.task,
        a.eval_episodes,
        a.eval_seed,
        out / "eval_ft",
        out / "eval_ft.log",
        "lerobot-eval fine-tuned",
    )
    summary["minutes"] = (time.time() - t_start) / 60
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(
        f"\n| {a.task} | episodes | success |\n|---|---|---|\n"
        f"| base, autonomous | {summary['base']['episodes']} | {summary['base']['success_pct']:.0f}% |\n"
        f"| base + flow control ({a.operator} operator) | {summary['recorded']['episodes']} | "
        f"{summary['recorded']['success_pct']:.0f}% |\n"
        f"| fine-tuned on {summary['selected']['successful']} successful, autonomous | {summary['finetuned']['episodes']} | "
        f"{summary['finetuned']['success_pct']:.0f}% |"
    )
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.2))
        vals = [
            summary["base"]["success_pct"],
            summary["recorded"]["success_pct"],
            summary["finetuned"]["success_pct"],
        ]
        ax.bar(
            ["base\nautonomous", "base +\nflow control", "fine-tuned\nautonomous"],
            vals,
            color=["#999", "#4a8", "#47c"],
        )
        ax.set_ylabel("success %")
        ax.set_ylim(0, 105)
        ax.set_title(f"{a.task}: fine-tuning on successful steered episodes")
        fig.tight_layout()
        fig.savefig(out / "summary.png", dpi=120)
    except Exception as e:  # a missing plot must not lose the numbers
        print(f"(plot skipped: {e})")
    print(f"\nwrote {out / 'summary.json'} and {out / 'summary.png'} ({summary['minutes']:.1f} min)")


if __name__ == "__main__":
    main()
