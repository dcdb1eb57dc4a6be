#!/usr/bin/env python
"""The paper's experiments in simulation on the shipped policies, paired on the same seeds.

    python scripts/reproduce_paper.py fig3 --episodes 60        # set vs add, tau sweep, joint-1 and keyboard
    python scripts/reproduce_paper.py fig6 --episodes 60        # change of mind: press onset x K
    python scripts/reproduce_paper.py baselines --episodes 60   # flow control vs partial noising / inversion / override
    python scripts/reproduce_paper.py fig5 --episodes 60        # five_block precision at gaps 0 / 2 / 4 cm, and K = 7 at 0 cm
    python scripts/reproduce_paper.py table1 --episodes 60      # marker_bowl: autonomous vs simulated operators
    python scripts/reproduce_paper.py table1 --task cup_stack   # the same on cup_stack (table1_cup_stack.*)
    python scripts/reproduce_paper.py all --smoke               # everything at tiny counts (CI)

Each writes ``<out>/<name>.json``, a markdown table ``<out>/<name>.md`` and a plot. Episode
counts and seeds are in every file.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def _save(out: Path, name: str, rows: list[dict], md: str, meta: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps({**meta, "rows": rows}, indent=2))
    (out / f"{name}.md").write_text(md + "\n")
    print(md)


def fig3(a, policy, pre, post, env, tb):
    conds = [tb.Condition("autonomous")]
    for mode in ("set", "add"):
        conds += [
            tb.Condition(f"joint1 {mode} +1 tau={t}", "joint", tau=t, mode=mode) for t in a.taus if t > 0
        ]
        conds += [
            tb.Condition(f"keyboard {mode} tau={t}", "keyboard", tau=t, mode=mode) for t in a.taus if t > 0
        ]
    rows, eps = tb.sweep(policy, pre, post, env, conds, a.seeds)
    tb.plot(rows, a.out / "fig3.png")
    tb.alignment_plot(
        {k: v for k, v in eps.items() if "keyboard set" in k or "joint1 set" in k},
        a.out / "fig4d_alignment.png",
        env.control_hz,
    )
    return rows, tb.table(rows)


def fig6(a, policy, pre, post, env, tb):
    conds = [tb.Condition("autonomous")]
    for start in a.onsets:
        conds += [
            tb.Condition(f"left from {start:g} s, K={k}", "keyboard", tau=16, start_s=start, perturb_steps=k)
            for k in a.ks
        ]
    rows, _ = tb.sweep(policy, pre, post, env, conds, a.seeds)
    tb.plot(rows, a.out / "fig6.png")
    change_of_mind_plot(rows, a.out / "fig6_k.png")
    return rows, tb.table(rows)


def change_of_mind_plot(rows: list[dict], path: Path) -> None:
    """Fig. 6 as the paper draws it: share reaching the left block against K, one line per onset."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 3.5))
    for start in sorted({r["start_s"] for r in rows if r["kind"] == "keyboard"}):
        sub = sorted(
            (r for r in rows if r["kind"] == "keyboard" and r["start_s"] == start),
            key=lambda r: r["perturb_steps"],
        )
        ks = [r["perturb_steps"] for r in sub]
        ax.plot(
            ks,
            [100 * r["reached_left"] / r["episodes"] for r in sub],
            marker="o",
            label=f"left from {start:g} s: reached",
        )
        ax.plot(
            ks,
            [100 * r["placed_left"] / r["episodes"] for r in sub],
            marker="x",
            ls="--",
            color=ax.lines[-1].get_color(),
            label=f"left from {start:g} s: placed",
        )
    auto = [r for r in rows if r["kind"] == "autonomous"]
    if auto:
        ax.axhline(
            100 * auto[0]["reached_left"] / auto[0]["episodes"],
            color="grey",
            lw=1,
            label="autonomous: reached left",
        )
    ax.set_xlabel("K (perturbed Euler steps of 10)")
    ax.set_ylabel("% of episodes")
    ax.set_ylim(0, 105)
    ax.set_title("change of mind: steering from 1 / 2 / 3 s", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def baselines(a, policy, pre, post, env, tb):
    from lerobot_flowcontrol.experiments.bench import steering_cost_shipped

    conds = [
        tb.Condition("autonomous"),
        tb.Condition("flow control set tau=16", "keyboard", tau=16),
        tb.Condition("flow control add tau=16", "keyboard", tau=16, mode="add"),
        tb.Condition("override tau=16", "keyboard", tau=16, mode="override"),
        tb.Condition("inversion tau=16", "keyboard", tau=16, mode="inversion"),
    ]
    conds += [
        tb.Condition(f"partial noising gamma={g:g} tau=16", "keyboard", tau=16, mode="partial", gamma=g)
        for g in a.gammas
    ]
    rows, _ = tb.sweep(policy, pre, post, env, conds, a.seeds, sample_distance=a.samples)
    # Added latency: steered / unsteered chunk time of each mode, interleaved, same model and input.
    cost = steering_cost_shipped(a.repeats, a.device, modes=[(c.mode, 0, c.gamma) for c in conds[1:]])
    for r, c in zip(rows[1:], cost, strict=False):
        r["chunk_ms"], r["chunk_time_ratio"] = c["steered_ms"], c["ratio"]
    rows[0]["chunk_ms"], rows[0]["chunk_time_ratio"] = cost[0]["unsteered_ms"], 1.0
    tb.plot(rows, a.out / "baselines.png")
    n = rows[0]["episodes"]
    lines = [
        "| method | n | fidelity: reached L | picked L | placed L = success L | success | distance to own samples | "
        "IC align | chunk ms | latency ratio |",
        "|---" * 10 + "|",
    ]
    for r in rows:
        al = "" if r.get("mean_alignment") is None else f"{r['mean_alignment']:.2f}"
        lines.append(
            f"| {r['condition']} | {n} | {r['reached_left']} | {r['picked_left']} | {r['placed_left']} | {r['success']} | "
            f"{r.get('sample_distance', float('nan')):.3f} | {al} | {r['chunk_ms']:.2f} | {r['chunk_time_ratio']:.2f} |"
        )
    return rows, "\n".join(lines) + (
        "\n\nfidelity = reached L (the operator meant the left block); conformity = success, and the RMS distance "
        f"(normalised action units, executed steps) from each steered chunk to the nearest of {a.samples} of the policy's "
        "own unsteered samples at the same observation (autonomous row: over all its chunks, the policy's own spread); "
        "IC align = cos(executed chunk, target) on the steered entries; latency = steered / unsteered "
        f"predict_action_chunk time ({a.repeats} interleaved calls, tau 8)."
    )


def fig5(a, *_):
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments import five_block as fb
    from lerobot_flowcontrol.experiments.rollouts import load_policy

    policy, pre, post = load_policy(a.policy or str(checkpoint_path("five_block")), device=a.device)
    rows = []
    for gap in a.gaps:
        conds = [fb.FiveBlockCondition("autonomous")]
        conds += [
            fb.FiveBlockCondition(_operator_row("average", k), "average", perturb_steps=k)
            for k in _ks(a, "fig5")
        ]
        if gap == min(a.gaps) and 7 not in _ks(a, "fig5"):  # the paper's change of mind at the tightest gap
            conds.append(fb.FiveBlockCondition(_operator_row("average", 7), "average", perturb_steps=7))
        rows += [fb.run_condition(policy, pre, post, gap, c, a.seeds) for c in conds]
    fb.plot(rows, a.out / "fig5.png")
    return rows, fb.table(rows) + (
        "\n\nThe drawn colour is not in the policy's observation: autonomously it picks "
        "by its prior (chance = 20%); the operator knows it and steers."
    )


# The operator rows' K (flow steps pushed toward the key's input) when --perturb-steps is not given:
# IC-only steering, and in table1 also K = 4, with which the shipped marker_bowl policy follows a
# steer it resists from the initial condition alone (docs/results.md, Table 1).
DEFAULT_KS = {"table1": [0, 4], "fig5": [0]}


def _ks(a, experiment: str) -> list[int]:
    return DEFAULT_KS[experiment] if a.perturb_steps is None else a.perturb_steps


def _operator_row(skill: str, k: int) -> str:
    return f"operator {skill}" + (f", K={k}" if k else "")


def table1(a, *_):
    """Table 1 on ``--task`` (marker_bowl or cup_stack): autonomous vs the simulated operators."""
    import numpy as np

    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import load_policy, run_episode, summarize
    from lerobot_flowcontrol.sim.operators import SimulatedOperator
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    task, marker = a.task, a.task == "marker_bowl"
    rows = []
    # Choice against execution: the paper's base fails marker_bowl by the wrong marker, not the
    # grasp; cup_stack's partial progress is the number of cups nested.
    extra = ["reached red", "picked red"] if marker else ["2+ cups nested"]
    lines = [
        f"| {task} | n | success | {' | '.join(extra)} | mean time s (successes) | steered steps |",
        "|---|---|---|" + "---|" * len(extra) + "---|---|",
    ]
    policy, pre, post = load_policy(a.policy or str(checkpoint_path(task)), device=a.device)
    policy.config.steering.tau = 16
    env = FlowControlPandaEnv(task, obs_images=False)
    from tqdm import tqdm

    conds = [("autonomous", None, 0)] + [
        (_operator_row(s, k), s, k) for s in a.operators for k in _ks(a, "table1")
    ]
    for name, skill, k in conds:
        op = None if skill is None else SimulatedOperator(skill, seed=7)
        policy.config.steering.perturb_steps = k
        res, nested = [], []
        for s in tqdm(a.seeds, desc=name, leave=False):
            res.append(run_episode(policy, pre, post, env, s, operator=op))
            nested.append(env.evaluate().get("stacked", 0))
        ok = [r for r in res if r.success]
        row = {
            "condition": name,
            "K": k,
            "episodes": len(res),
            "success": len(ok),
            "mean_seconds_success": float(np.mean([r.seconds for r in ok])) if ok else None,
            "mean_steered_steps": float(np.mean([r.steered_steps for r in res])),
        }
        if marker:
            counts = summarize(res, objects=("marker_red",))
            row["reached_red"], row["picked_red"] = counts["reached_marker_red"], counts["picked_marker_red"]
            cells = [row["reached_red"], row["picked_red"]]
        else:
            row["nested_2_or_more"] = sum(n >= 2 for n in nested)
            cells = [row["nested_2_or_more"]]
        rows.append(row)
        t = "-" if row["mean_seconds_success"] is None else f"{row['mean_seconds_success']:.1f}"
        lines.append(
            f"| {name} | {len(res)} | {len(ok)} | {' | '.join(map(str, cells))} | {t} | "
            f"{row['mean_steered_steps']:.0f} |"
        )
    return rows, "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", choices=["fig3", "fig5", "fig6", "baselines", "table1", "all"])
    p.add_argument("--episodes", type=int, default=60)
    p.add_argument("--seed", type=int, default=100000)
    p.add_argument("--taus", type=int, nargs="*", default=[2, 4, 6, 8, 16])
    p.add_argument("--onsets", type=float, nargs="*", default=[1.0, 2.0, 3.0])
    p.add_argument("--ks", type=int, nargs="*", default=[0, 2, 4, 7, 10])
    p.add_argument("--gammas", type=float, nargs="*", default=[0.3, 0.5, 0.7])
    p.add_argument("--gaps", type=int, nargs="*", default=[0, 2, 4], help="five_block gaps in cm (fig5)")
    p.add_argument(
        "--samples", type=int, default=8, help="own samples per chunk for the conformity distance (baselines)"
    )
    p.add_argument("--repeats", type=int, default=50, help="timed chunk calls per mode (baselines latency)")
    p.add_argument(
        "--policy",
        default=None,
        help="the policy, a shipped checkpoint's name or a directory (default: the experiment's shipped one: "
        "two_block for fig3, fig6 and baselines, the task's for table1 and fig5)",
    )
    p.add_argument(
        "--task",
        choices=["marker_bowl", "cup_stack"],
        default="marker_bowl",
        help="table1's task (default: marker_bowl)",
    )
    p.add_argument(
        "--operators",
        nargs="*",
        default=["expert", "average", "novice"],
        help="table1: the simulated operators' skills, after the autonomous row (default: expert average novice)",
    )
    p.add_argument(
        "--perturb-steps",
        type=int,
        nargs="*",
        default=None,
        help="table1 and fig5: K of the operator rows, the first K flow steps pushed toward the key's input "
        "(--policy.steering.perturb_steps; 0 = initial condition only); one row per K "
        f"(default: table1 {DEFAULT_KS['table1']}, fig5 {DEFAULT_KS['fig5']}, and fig5 adds K = 7 at its smallest gap)",
    )
    p.add_argument("--out", default="docs/results")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    p.add_argument("--smoke", action="store_true", help="2 episodes, one value per sweep (CI)")
    a = p.parse_args()
    if a.smoke:
        a.episodes, a.taus, a.onsets, a.ks, a.gammas, a.gaps, a.samples, a.repeats = (
            2,
            [8],
            [1.0],
            [0, 4],
            [0.5],
            [0],
            2,
            3,
        )
    import torch

    torch.set_num_threads(1)
    a.out = Path(a.out)
    a.out.mkdir(parents=True, exist_ok=True)
    a.seeds = range(a.seed, a.seed + a.episodes)
    if a.policy:
        if a.experiment == "all":
            p.error("--policy names one experiment's policy: run the experiments one by one with it")
        from lerobot_flowcontrol.checkpoints import policy_path

        a.policy = policy_path(a.policy)
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments import two_block as tb
    from lerobot_flowcontrol.experiments.rollouts import load_policy
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    todo = ["fig3", "fig5", "fig6", "baselines", "table1"] if a.experiment == "all" else [a.experiment]
    policy = pre = post = env = None
    for name in todo:
        t0 = time.time()
        if name not in ("table1", "fig5") and policy is None:
            policy, pre, post = load_policy(a.policy or str(checkpoint_path("two_block")), device=a.device)
            env = FlowControlPandaEnv("two_block", obs_images=False)
        rows, md = {"fig3": fig3, "fig5": fig5, "fig6": fig6, "baselines": baselines, "table1": table1}[name](
            a, policy, pre, post, env, tb
        )
        meta = {
            "experiment": name,
            "episodes": a.episodes,
            "seeds": [a.seed, a.seed + a.episodes - 1],
            "seconds": time.time() - t0,
        }
        saved = name if name != "table1" or a.task == "marker_bowl" else f"table1_{a.task}"
        _save(
            a.out, saved, rows, f"### {name} ({a.episodes} paired episodes, seeds {a.seed}+)\n\n" + md, meta
        )


if __name__ == "__main__":
    main()
