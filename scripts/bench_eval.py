"""Episodes per minute of ``lerobot-eval`` on the simulation, by number of vectorised envs.

Runs the real ``lerobot-eval`` for each ``--eval.batch_size`` in ``--envs``, with LeRobot's
``AsyncVectorEnv`` (one process per env, the default) and with ``SyncVectorEnv``, on the same
seeds, and prints episodes per minute (wall clock, process start and LeRobot's videos of the first
10 episodes included) with the success rate.
Sync and async runs of one batch size must give the same episodes (the policy's noise is drawn in
the main process either way); the script says so when they do not.

    python scripts/bench_eval.py --episodes 12 --envs 1 2 4
    python scripts/bench_eval.py --policy $(lerobot-flowcontrol checkpoint pi05_two_block) \
        --env-arg=--env.cameras='[scene,wrist]' --env-arg=--env.image_size=32
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def eval_once(
    policy: str, task: str, episodes: int, envs: int, use_async: bool, extra: list[str], seed: int
) -> dict:
    with tempfile.TemporaryDirectory() as out:
        cmd = [
            str(BIN / "lerobot-eval"),
            f"--policy.path={policy}",
            "--policy.device=cpu",
            "--env.type=flowcontrol_panda",
            f"--env.task={task}",
            f"--eval.n_episodes={episodes}",
            f"--eval.batch_size={envs}",
            f"--eval.use_async_envs={str(use_async).lower()}",
            f"--seed={seed}",
            f"--output_dir={out}",
            *extra,
        ]
        env = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl")
        start = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - start
        if r.returncode != 0:
            sys.exit(f"lerobot-eval failed ({' '.join(cmd)}):\n{r.stderr[-3000:]}")
        info = json.loads(Path(out, "eval_info.json").read_text())
    successes = info["per_task"][0]["metrics"]["successes"]
    return {
        "envs": envs,
        "async": use_async,
        "episodes": len(successes),
        "wall_s": round(wall, 1),
        "episodes_per_min": round(60 * len(successes) / wall, 2),
        "success": sum(bool(s) for s in successes),
        "successes": [bool(s) for s in successes],
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--policy", default=None, help="checkpoint path (default: the shipped two_block)")
    parser.add_argument("--task", default="two_block")
    parser.add_argument("--episodes", type=int, default=12)
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--seed", type=int, default=100000)
    parser.add_argument(
        "--env-arg", action="append", default=[], help="an extra lerobot-eval flag (repeatable)"
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args()
    if args.policy is None:
        from lerobot_flowcontrol.checkpoints import checkpoint_path

        args.policy = str(checkpoint_path("two_block"))
    rows = []
    for envs in args.envs:
        for use_async in [False] if envs == 1 else [True, False]:  # LeRobot runs 1 env in-process
            row = eval_once(args.policy, args.task, args.episodes, envs, use_async, args.env_arg, args.seed)
            rows.append(row)
            kind = "async" if use_async else "sync"
            print(
                f"envs={envs} {kind:>5}: {row['episodes_per_min']:6.2f} episodes/min "
                f"({row['episodes']} in {row['wall_s']} s), success {row['success']}/{row['episodes']}",
                flush=True,
            )
    for envs in args.envs:
        pair = [r for r in rows if r["envs"] == envs]
        if len(pair) == 2 and pair[0]["successes"] != pair[1]["successes"]:
            print(
                f"envs={envs}: async and sync episodes differ: {pair[0]['successes']} vs {pair[1]['successes']}"
            )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
