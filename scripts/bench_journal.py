"""What the crash journal costs a recording: per control tick (inside the loop) and per episode
(at the boundary), and what ``lerobot-flowcontrol recover`` takes.

Drives the real :class:`~lerobot_flowcontrol.data.journal.EpisodeJournal` with lerobot-record's
own boundary lines, on the Panda's observation (8 joint scalars, two camera arrays the journal
skips) and action (8 values), for episodes of 15 fps x ``--seconds``; then times ``recover`` on the
state-only dataset of a real ``lerobot-record`` killed in its third episode (``--recording`` ROOT, a
copy is used; see tests/e2e/test_crash_recovery_cli.py for how one is made).

    python scripts/bench_journal.py --seconds 2 60 600
    python scripts/bench_journal.py --recording /tmp/crashed_dataset
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lerobot_flowcontrol.data import journal as journal_mod
from lerobot_flowcontrol.data.journal import journal_for

FPS = 15
log = logging.getLogger("lerobot.record")


def bench_journal(seconds: list[float]) -> None:
    logging.getLogger().setLevel(logging.INFO)
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        (root / "meta").mkdir(parents=True)
        info = root / "meta" / "info.json"
        sys.argv = ["lerobot-record", f"--dataset.root={root}", "--dataset.single_task=bench"]
        journal_mod._JOURNALS.clear()
        journal = journal_for(object())
        images = {c: np.zeros((224, 224, 3), np.uint8) for c in ("scene", "wrist")}
        print(f"{'episode':>10} {'frames':>7} {'per tick (us)':>14} {'boundary (ms)':>14} {'file (KB)':>10}")
        for ep, s in enumerate(seconds):
            info.write_text(json.dumps({"total_episodes": ep}))
            log.info(f"Recording episode {ep}")
            n = int(s * FPS)
            obs = [
                {**{f"joint{j}.pos": float(v) for j, v in enumerate(rng.normal(size=8))}, **images}
                for _ in range(n)
            ]
            act = [{f"joint{j}.vel": float(v) for j, v in enumerate(rng.normal(size=8))} for _ in range(n)]
            t0 = time.perf_counter()
            for o, a in zip(obs, act, strict=True):
                journal.observe(o)
                journal.act(a)
            per_tick = (time.perf_counter() - t0) / n
            info.write_text(json.dumps({"total_episodes": ep + 1}))
            log.info("Stop recording" if ep == len(seconds) - 1 else f"Recording episode {ep + 1}")
            _, frames, boundary = journal.written[-1]
            size = journal_mod.journal_file(root, ep).stat().st_size / 1024
            print(f"{s:>9g}s {frames:>7} {per_tick * 1e6:>14.1f} {boundary * 1000:>14.1f} {size:>10.0f}")
        journal.close()
    print(f"(a control tick at {FPS} fps is {1e6 / FPS:.0f} us)")


def bench_recover(recording: Path) -> None:
    from lerobot_flowcontrol.data.recover import recover

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / recording.name
        shutil.copytree(recording, root)
        report = recover(root)
        print(f"recover: {report.summary()}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, nargs="+", default=[2, 60, 600], help="episode lengths")
    ap.add_argument("--recording", type=Path, default=None, help="a killed recording to time recover on")
    args = ap.parse_args()
    bench_journal(args.seconds)
    if args.recording is not None:
        bench_recover(args.recording)


if __name__ == "__main__":
    main()
