#!/usr/bin/env python
"""Benchmark the simulation: step rates (physics, env, env + 2 cameras) and expert success.

LP_NUM_THREADS=1 python scripts/bench_sim.py --episodes 40 [--robot panda|so101|both]
"""

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from lerobot_flowcontrol.experiments.sim_speed import main  # noqa: E402

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=40, help="expert episodes per task (default: 40)")
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--robot", choices=["panda", "so101", "both"], default="both", help="(default: both)")
    a = p.parse_args()
    main(
        episodes=a.episodes,
        image_size=a.image_size,
        robots=("panda", "so101") if a.robot == "both" else (a.robot,),
    )
