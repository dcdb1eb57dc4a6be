#!/usr/bin/env python
"""Flow control with Real-Time Chunking, in the closed-loop harness at a fixed inference delay.

The shipped two_block policy on the simulated Panda, RTC on and off on the same seeds, with the
left key held for the first second (the paper's user path) and with no key. Prints reached-left,
placed, success and the action jump where one chunk hands over to the next (max over the arm
joints, rad/s), and writes a JSON next to the table.

MUJOCO_GL=egl python scripts/eval_rtc.py [--episodes 60] [--delay 2] [--max-guidance 10] [--out outputs/rtc]
"""

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=60, help="seeds 0..N-1 (default: 60)")
    p.add_argument("--delay", type=int, default=2, help="inference delay, control steps (default: 2)")
    p.add_argument(
        "--max-guidance",
        type=float,
        default=10.0,
        help="RTC's max_guidance_weight (default: 10, LeRobot's)",
    )
    p.add_argument("--policy", default="two_block", help="a shipped checkpoint name (default: two_block)")
    p.add_argument("--out", default="outputs/rtc", help="output directory (default: outputs/rtc)")
    p.add_argument(
        "--chunk-time-only",
        action="store_true",
        help="only time chunks with and without RTC (interleaved calls), no episodes",
    )
    a = p.parse_args()

    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import load_policy
    from lerobot_flowcontrol.experiments.rtc import chunk_time_ratio, run_rtc_episode
    from lerobot_flowcontrol.plugin import register
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    register()
    policy, pre, post = load_policy(str(checkpoint_path(a.policy)))
    env = FlowControlPandaEnv("two_block", obs_images=False)
    if a.chunk_time_only:
        t = chunk_time_ratio(policy, pre, env, delay=a.delay, max_guidance_weight=a.max_guidance)
        print(f"chunk time: RTC off {t['off_ms']:.1f} ms, on {t['on_ms']:.1f} ms, ratio {t['ratio']:.2f}")
        return
    rows = []
    for rtc in (False, True):
        for key in (None, "left"):
            res = [
                run_rtc_episode(
                    policy,
                    pre,
                    post,
                    env,
                    s,
                    rtc=rtc,
                    delay=a.delay,
                    key=key,
                    max_guidance_weight=a.max_guidance,
                )
                for s in tqdm(range(a.episodes), desc=f"rtc {'on' if rtc else 'off'}, key {key or '-'}")
            ]
            jumps = np.concatenate([r.jumps for r in res if r.jumps])
            rows.append(
                {
                    "rtc": rtc,
                    "key": key or "",
                    "episodes": len(res),
                    "reached_left": sum(r.reached == "block_left" for r in res),
                    "placed_left": sum(r.placed == "left" for r in res),
                    "success": sum(r.success for r in res),
                    "jump_mean": float(jumps.mean()),
                    "jump_p95": float(np.percentile(jumps, 95)),
                }
            )
    print(
        f"\ntwo_block, {a.episodes} seeds, inference delay {a.delay} steps, max guidance {a.max_guidance:g}"
    )
    print(
        f"{'RTC':<4} {'key':<5} {'reached L':>9} {'placed L':>8} {'success':>7} {'jump mean':>9} {'jump p95':>8}"
    )
    for r in rows:
        print(
            f"{'on' if r['rtc'] else 'off':<4} {r['key'] or '-':<5} {r['reached_left']:>9} {r['placed_left']:>8} "
            f"{r['success']:>7} {r['jump_mean']:>9.3f} {r['jump_p95']:>8.3f}"
        )
    timing = chunk_time_ratio(policy, pre, env, delay=a.delay, max_guidance_weight=a.max_guidance)
    print(
        f"chunk time (median of {timing['repeats']} interleaved calls): RTC off {timing['off_ms']:.1f} ms, "
        f"on {timing['on_ms']:.1f} ms, ratio {timing['ratio']:.2f}"
    )
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"rtc_guidance{a.max_guidance:g}"
    payload = {"delay": a.delay, "max_guidance_weight": a.max_guidance, "rows": rows, "chunk_time": timing}
    (out / f"{stem}.json").write_text(json.dumps(payload, indent=2))


if __name__ == "__main__":
    main()
