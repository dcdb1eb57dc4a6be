#!/usr/bin/env python
"""two_block in closed loop: autonomous vs the keyboard user path (hold "left" until the arm heads
to the left block, then let go) at several tau, on the same seeds. Prints reached / picked /
placed per side, success and time.

    python scripts/eval_two_block.py --policy PATH --episodes 60 --taus 4 8 16
"""

import argparse
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from tqdm import tqdm  # noqa: E402

from lerobot_flowcontrol.experiments.rollouts import (  # noqa: E402
    load_policy,
    press_left_until_near_left_block,
    run_episode,
    summarize,
)
from lerobot_flowcontrol.sim.env import FlowControlPandaEnv  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", required=True, help="steerable policy checkpoint (e.g. smallflow_fc)")
    p.add_argument("--episodes", type=int, default=60)
    p.add_argument("--seed", type=int, default=100000, help="first env seed (default: 100000, unseen in demos)")
    p.add_argument("--taus", type=int, nargs="*", default=[4, 8, 16])
    p.add_argument("--json", default=None, help="also write the rows to this file")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1: fastest for a 1 M-parameter policy)")
    a = p.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    policy, pre, post = load_policy(a.policy)
    env = FlowControlPandaEnv("two_block", obs_images=False)
    rows = []
    conditions = [("autonomous", None, None)] + [(f"keyboard left, tau={t}", press_left_until_near_left_block(), t) for t in a.taus]
    for name, op, tau in conditions:
        if tau is not None:
            policy.config.steering.tau = tau
        res = [run_episode(policy, pre, post, env, a.seed + i, operator=op)
               for i in tqdm(range(a.episodes), desc=name, unit="ep")]
        rows.append({"condition": name, **summarize(res)})
    hdr = f"{'condition':<24} {'n':>3} {'succ':>4} | {'reach L':>7} {'pick L':>6} {'place L':>7} | {'reach R':>7} {'pick R':>6} {'place R':>7} | {'time s':>6}"
    print(hdr)
    for r in rows:
        print(f"{r['condition']:<24} {r['episodes']:>3} {r['success']:>4} | {r['reached_left']:>7} {r['picked_left']:>6} {r['placed_left']:>7} | "
              f"{r['reached_right']:>7} {r['picked_right']:>6} {r['placed_right']:>7} | {r['mean_seconds']:>6.1f}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
