"""five_block precision (the paper's Fig. 5): five 2 cm blocks in a row, gaps of 0 / 2 / 4 cm, one
colour drawn per episode. A state-only policy cannot know which colour was drawn (the draw is not
in its observation), so autonomously it picks a block by its own prior; a simulated operator who
knows the colour steers toward it through the keyboard path (IK, normaliser, initial condition).

Each episode is classified by the block that went into the hole (``placed``) and by the block the
gripper first went down to (``reached``): correct, off by one (a neighbour of the drawn block),
further off, or none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from lerobot_flowcontrol.sim.operators import SimulatedOperator
from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv
from lerobot_flowcontrol.sim.tasks import FIVE_COLORS

from .rollouts import run_episode


@dataclass(frozen=True)
class FiveBlockCondition:
    name: str
    operator: str | None = None  # skill of the simulated operator; None = autonomous
    tau: int = 16
    perturb_steps: int = 0  # K


def _offset(color: str, drawn: str) -> int | None:
    return abs(FIVE_COLORS.index(color) - FIVE_COLORS.index(drawn)) if color in FIVE_COLORS else None


def classify(block: str, drawn: str) -> str:
    """``correct`` | ``off_by_one`` | ``further`` | ``none`` for a block name or colour."""
    off = _offset(block.removeprefix("block_"), drawn) if block else None
    return "none" if off is None else "correct" if off == 0 else "off_by_one" if off == 1 else "further"


def run_condition(
    policy,
    pre,
    post,
    gap_cm: int,
    cond: FiveBlockCondition,
    seeds,
    progress: bool = True,
    operator_seed: int = 7,
) -> dict:
    env = FlowControlPandaEnv("five_block", obs_images=False, gap_cm=gap_cm)
    steering = policy.config.steering
    steering.mode, steering.tau, steering.perturb_steps = "set", cond.tau, cond.perturb_steps
    op = SimulatedOperator(cond.operator, seed=operator_seed) if cond.operator else None
    counts = {
        f"{w}_{c}": 0 for w in ("placed", "reached") for c in ("correct", "off_by_one", "further", "none")
    }
    success, seconds = 0, []
    for s in tqdm(
        list(seeds), desc=f"{cond.name} gap {gap_cm} cm", unit="ep", leave=False, disable=not progress
    ):
        r = run_episode(policy, pre, post, env, s, operator=op)
        drawn = env.facts["correct_color"]
        # At 0 cm two blocks may drop in together: the drawn one among them counts as correct (paper).
        placed = {classify(p, drawn) for p in r.placed.split(",") if p}
        placed_cls = next((c for c in ("correct", "off_by_one", "further") if c in placed), "none")
        counts[f"placed_{placed_cls}"] += 1
        counts[f"reached_{classify(r.reached, drawn)}"] += 1
        success += r.success
        seconds.append(r.seconds)
    env.close()
    return {
        "condition": cond.name,
        "gap_cm": gap_cm,
        "operator": cond.operator,
        "tau": cond.tau,
        "K": cond.perturb_steps,
        "episodes": len(seconds),
        "success": success,
        **counts,
        "mean_seconds": float(np.mean(seconds)) if seconds else 0.0,
    }


def table(rows: list[dict]) -> str:
    lines = [
        "| condition | gap cm | n | success | placed correct | placed off-by-one | placed further | none placed "
        "| reached correct | reached off-by-one | mean s |",
        "|---" * 11 + "|",
    ]
    for r in rows:
        lines.append(
            f"| {r['condition']} | {r['gap_cm']} | {r['episodes']} | {r['success']} | {r['placed_correct']} | "
            f"{r['placed_off_by_one']} | {r['placed_further']} | {r['placed_none']} | {r['reached_correct']} | "
            f"{r['reached_off_by_one']} | {r['mean_seconds']:.1f} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["condition"] for r in rows))
    gaps = sorted({r["gap_cm"] for r in rows})
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.6), sharey=True, squeeze=False)
    parts = [
        ("placed_correct", "correct", "#2a9d8f"),
        ("placed_off_by_one", "off by one", "#e9c46a"),
        ("placed_further", "further", "#e76f51"),
        ("placed_none", "none placed", "#bbbbbb"),
    ]
    for ax, name in zip(axes[0], names, strict=False):
        sub = {r["gap_cm"]: r for r in rows if r["condition"] == name}
        xs = [g for g in gaps if g in sub]
        bottom = np.zeros(len(xs))
        for key, label, color in parts:
            vals = np.array([100.0 * sub[g][key] / max(1, sub[g]["episodes"]) for g in xs])
            ax.bar([str(g) for g in xs], vals, bottom=bottom, color=color, label=label)
            bottom += vals
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("gap between blocks (cm)")
    axes[0][0].set_ylabel("% of episodes (block in the hole)")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    fig.suptitle("five_block: which block went into the hole, relative to the drawn colour", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
