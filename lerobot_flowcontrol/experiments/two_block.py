"""two_block sweeps: autonomous vs steering, paired on the same env and torch seeds.

Conditions (see :func:`conditions`): the autonomous policy; the keyboard user path (hold "left"
until the TCP is within 5 cm of the left block in y, through IK and the normaliser, then let go)
at several tau; the paper's joint-1 protocol ("set" / "add" joint 1 to +1 normalised at every
chunk); and expert hand-overs (the scripted expert drives the first second toward one block,
then the policy finishes), which measure how well each mode is *executed*.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from lerobot_flowcontrol.embodiment import EE_DELTA, JOINT_VELOCITY
from lerobot_flowcontrol.sim.robots import sim_robot_of

from .rollouts import (
    EpisodeResult,
    JointInput,
    observation_batch,
    press_left_until_near_left_block,
    run_episode,
    summarize,
)


@dataclass(frozen=True)
class Condition:
    name: str
    kind: str = "autonomous"  # autonomous | keyboard | joint | handover
    tau: int = 0
    mode: str = "set"
    value: float = 1.0
    side: str = ""
    start_s: float = 0.0  # keyboard: when the press begins
    perturb_steps: int = 0  # K
    gamma: float = 0.5  # partial noising level


def conditions(
    keyboard_taus=(4, 8, 16), joint_taus=(2, 4, 6, 8), joint_modes=("set", "add"), handover: bool = True
) -> list[Condition]:
    out = [Condition("autonomous")]
    out += [Condition(f"keyboard left tau={t}", "keyboard", tau=t) for t in keyboard_taus]
    out += [
        Condition(f"joint1 {m} +1 tau={t}", "joint", tau=t, mode=m) for m in joint_modes for t in joint_taus
    ]
    if handover:
        out += [Condition(f"expert 1 s to {s}, then policy", "handover", side=s) for s in ("left", "right")]
    return out


def run_condition(
    policy,
    pre,
    post,
    env,
    cond: Condition,
    seeds,
    progress: bool = True,
    frame_every: int = 0,
    sample_distance: int = 0,
) -> list[EpisodeResult]:
    steering = policy.config.steering
    steering.mode = cond.mode
    steering.perturb_steps = cond.perturb_steps
    steering.gamma = cond.gamma
    if cond.tau:
        steering.tau = cond.tau
    kw: dict = {}
    if cond.kind == "keyboard":
        kw["operator"] = press_left_until_near_left_block(start_s=cond.start_s)
    elif cond.kind == "joint":
        kw["joint_input"] = JointInput((0,), cond.value)
    elif cond.kind == "handover":
        kw.update(expert_side=cond.side, handover_steps=round(sim_robot_of(env).handover_s * env.control_hz))
    it = tqdm(list(seeds), desc=cond.name, unit="ep", leave=False, disable=not progress)
    return [
        run_episode(policy, pre, post, env, s, frame_every=frame_every, sample_distance=sample_distance, **kw)
        for s in it
    ]


def sweep(
    policy, pre, post, env, conds: list[Condition], seeds, progress: bool = True, sample_distance: int = 0
) -> tuple[list[dict], dict]:
    rows, episodes = [], {}
    bar = tqdm(conds, desc="two_block sweep", unit="condition", disable=not progress)
    for c in bar:
        bar.set_postfix_str(c.name)
        res = run_condition(
            policy, pre, post, env, c, seeds, progress=progress, sample_distance=sample_distance
        )
        episodes[c.name] = res
        row = {"condition": c.name, **asdict(c), **summarize(res)}
        al = [a for r in res for _, a in r.alignment]
        row["mean_alignment"] = float(np.mean(al)) if al else None
        rows.append(row)
    return rows, episodes


@torch.no_grad()
def decision_dims(policy, pre, env, seeds, samples: int = 200, window_s: float = 0.5) -> dict:
    """Which action dims carry the left/right decision in the first chunk.

    Samples ``samples`` first chunks at each seed's start state, calls a chunk "left" when its
    actions over the first ``window_s`` seconds (8 steps on the Panda) move the TCP > 1 cm toward +y (Jacobian at the start pose; joint
    velocities integrated, or joint targets less the start joints; end-effector deltas summed), and returns the share of left
    chunks and, per dim, the mean |left - right| gap in normalised units.
    """
    emb = env.embodiment
    kin = emb.kinematics()
    steps = round(window_s * emb.control_hz)
    mode = getattr(env, "action_mode", JOINT_VELOCITY)
    gaps, left_share = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.reset()
        torch.manual_seed(seed)
        b = {
            k: v * samples if isinstance(v, list) else v.repeat(samples, *([1] * (v.dim() - 1)))
            for k, v in observation_batch(obs, env).items()
        }
        chunk = policy.predict_action_chunk(pre(b))  # normalised
        raw = policy.action_normalizer.unnormalize(chunk)
        if mode == EE_DELTA:  # the TCP's own sideways deltas
            dy = raw[:, :steps, 1].sum(1).numpy()
        else:
            if mode == JOINT_VELOCITY:
                dq = raw[:, :steps, : emb.n_joints].sum(1).numpy() / emb.control_hz
            else:
                dq = emb.joints_to_rad(raw[:, steps - 1, : emb.n_joints].numpy()) - emb.joints_to_rad(env.q)
            dy = (kin.jacobian(emb.joints_to_rad(env.q))[:3] @ dq.T)[1]
        left, right = dy > 0.01, dy < -0.01
        left_share.append(float(left.mean()))
        if left.any() and right.any():
            gaps.append(
                (chunk[left][:, :steps].mean((0, 1)) - chunk[right][:, :steps].mean((0, 1))).abs().numpy()
            )
    policy.reset()
    gap = np.mean(gaps, axis=0) if gaps else np.full(policy.action_dim, np.nan)
    return {
        "first_chunk_left_share": float(np.mean(left_share)),
        "gap_per_dim": [float(g) for g in gap],
        "seeds": len(list(seeds)),
        "samples": samples,
    }


HEADER = (
    "| condition | n | success | reached L | picked L | placed L | reached R | picked R | placed R | time s | IC align |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|"
)


def table(rows: list[dict]) -> str:
    lines = [HEADER]
    for r in rows:
        al = "" if r.get("mean_alignment") is None else f"{r['mean_alignment']:.2f}"
        lines.append(
            f"| {r['condition']} | {r['episodes']} | {r['success']} | {r['reached_left']} | {r['picked_left']} | "
            f"{r['placed_left']} | {r['reached_right']} | {r['picked_right']} | {r['placed_right']} | "
            f"{r['mean_seconds']:.1f} | {al} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict], path: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["condition"] for r in rows]
    keys = [
        ("reached_left", "reached left"),
        ("placed_left", "placed left"),
        ("reached_right", "reached right"),
        ("placed_right", "placed right"),
        ("success", "success"),
    ]
    x = np.arange(len(rows))
    w = 0.16
    fig, ax = plt.subplots(figsize=(max(7, 1.1 * len(rows)), 4))
    for i, (k, label) in enumerate(keys):
        ax.bar(x + (i - 2) * w, [100 * r[k] / max(r["episodes"], 1) for r in rows], w, label=label)
    ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("% of episodes")
    ax.set_ylim(0, 105)
    ax.set_title(f"{title}two_block, {rows[0]['episodes']} paired episodes per condition")
    ax.legend(fontsize=8, ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.35))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def alignment_plot(episodes: dict[str, list[EpisodeResult]], path: Path, hz: int) -> Path | None:
    """IC alignment of each steered chunk against the episode time (Fig. 4d's question), in 1 s bins."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    bin_steps = hz
    any_line = False
    for name, res in episodes.items():
        pts = [(s, a) for r in res for s, a in r.alignment]
        if not pts:
            continue
        s, a = np.array(pts).T
        bins = (s // bin_steps).astype(int)
        xs = sorted(set(bins))
        ax.plot(
            [b * bin_steps / hz for b in xs], [a[bins == b].mean() for b in xs], marker="o", ms=3, label=name
        )
        any_line = True
    if not any_line:
        plt.close(fig)
        return None
    ax.set_xlabel("time in episode (s)")
    ax.set_ylabel("cos(generated, IC) on steered entries")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def image_strip(
    steered: EpisodeResult, unsteered: EpisodeResult, path: Path, hz: int, columns: int = 6
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [("unsteered", unsteered), ("steered (left key)", steered)]
    fig, axes = plt.subplots(2, columns, figsize=(2 * columns, 4.3))
    for r, (label, ep) in enumerate(rows):
        idx = np.linspace(0, len(ep.frames) - 1, columns).round().astype(int) if ep.frames else []
        for c in range(columns):
            ax = axes[r, c]
            ax.axis("off")
            if len(idx):
                step, img = ep.frames[idx[c]]
                ax.imshow(img)
                ax.set_title(f"{label}, {step / hz:.1f} s" if c == 0 else f"{step / hz:.1f} s", fontsize=8)
    fig.suptitle(
        f"seed {steered.seed}: unsteered reached {unsteered.reached or '-'}, steered reached {steered.reached or '-'}",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def save(rows: list[dict], out: Path, extra: dict | None = None, stem: str = "two_block_sweep") -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{stem}.json"
    path.write_text(json.dumps({"rows": rows, **(extra or {})}, indent=2))
    return path
