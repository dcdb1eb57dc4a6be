"""Keyboard steering: IK, key sources, the teleop wiring through the real classes, lerobot-record."""

from __future__ import annotations

import json
import os
import pty
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from lerobot_stats_check import assert_stats_as_lerobot_computes
from torchcodec_check import SETUP_HINT, torchcodec_failures

from lerobot_flowcontrol.data.steer_log import ADDED_FEATURES, ENV_STATE
from lerobot_flowcontrol.sim.robots.panda import HOME_Q

BIN = Path(sys.executable).parent

POSES = [
    HOME_Q,
    HOME_Q + np.array([0.3, 0.2, -0.2, 0.3, 0.1, -0.2, 0.4]),
    HOME_Q + np.array([-0.5, 0.4, 0.3, 0.5, -0.3, 0.3, -0.6]),
]


def _record_cmd(policy, root, episodes=2, keys="scripted:left_arrow@0.2-0.9,y@1.0-1.4", seconds=2, extra=()):
    return [
        str(BIN / "lerobot-record"),
        "--robot.type=flowcontrol_panda_sim",
        "--robot.image_size=32",
        "--teleop.type=flowcontrol_keyboard",
        f"--teleop.policy_path={policy}",
        f"--teleop.key_source={keys}",
        "--dataset.repo_id=local/steered",
        f"--dataset.root={root}",
        f"--dataset.num_episodes={episodes}",
        f"--dataset.episode_time_s={seconds}",
        "--dataset.reset_time_s=0.3",
        "--dataset.single_task=put the block in the hole",
        "--dataset.push_to_hub=false",
        "--play_sounds=false",
        "--dataset.fps=15",
        *extra,
    ]


def test_terminal_source_reads_a_real_tty(cli_env):
    """Arrow escape sequences written to a pseudo-terminal are held for hold_s, then released."""
    code = (
        "import sys, time\n"
        "from lerobot_flowcontrol.teleop.keys import TerminalKeySource\n"
        "s = TerminalKeySource(hold_s=0.3); s.start(); print('ready', flush=True)\n"
        "t = time.time(); seen = set()\n"
        "while time.time() - t < 2.0:\n"
        "    st = s.poll(); seen |= set(st.held); time.sleep(0.02)\n"
        "s.stop(); print('seen', sorted(seen), flush=True)\n"
    )
    master, slave = pty.openpty()
    p = subprocess.Popen(
        [sys.executable, "-c", code],
        stdin=slave,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=cli_env(),
    )
    os.close(slave)
    line = p.stdout.readline()
    assert "ready" in line, p.stderr.read()
    os.write(master, b"\x1b[D")  # left arrow
    time.sleep(0.1)
    os.write(master, b"w")
    out, err = p.communicate(timeout=30)
    os.close(master)
    assert "left" in out and "up" in out, (out, err)


def test_lerobot_record_writes_steering_features_and_labels(cli_env, pi05_fc_ckpt, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "steered"
    r = subprocess.run(
        _record_cmd(pi05_fc_ckpt, root), capture_output=True, text=True, env=cli_env(), cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr[-3000:]
    # Issue 44: the real lerobot-record with the teleop prints no torchcodec load failure.
    assert not torchcodec_failures(r.stdout + r.stderr), SETUP_HINT
    ds = LeRobotDataset("local/steered", root=root, video_backend="pyav")
    assert ds.num_episodes == 2
    for k in ("steer.active", "steer.keys", "steer.cartesian", "steer.user_action", "next.success"):
        assert k in ds.features
    active = np.array([bool(ds[i]["steer.active"]) for i in range(ds.num_frames)])
    assert 0 < active.sum() < ds.num_frames  # left held from 0.2 s to 0.9 s of each episode
    first = next(i for i in range(ds.num_frames) if active[i])
    np.testing.assert_allclose(ds[first]["steer.cartesian"].numpy(), [0, 0.1, 0], atol=1e-6)
    recs = [
        json.loads(line) for line in (root / "meta" / "flowcontrol_episodes.jsonl").read_text().splitlines()
    ]
    assert [r["label_source"] for r in recs] == ["keys", "keys"] and all(r["success"] for r in recs)
    assert [r["trials"] for r in recs] == [[0], [1]]  # a fresh sim trial per episode
    # The attached features have LeRobot's stats, global and per episode (a policy normalises with them).
    assert_stats_as_lerobot_computes(root, [*ADDED_FEATURES, ENV_STATE], tmp_path)

    # LeRobot's own viewer reads the steered dataset (rerun-sdk comes with the package).
    viz = subprocess.run(
        [str(BIN / "lerobot-dataset-viz"), "--repo-id", "local/steered", "--root", str(root)]
        + [
            "--episode-index",
            "0",
            "--save",
            "1",
            "--output-dir",
            str(tmp_path / "viz"),
            "--num-workers",
            "0",
        ],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert viz.returncode == 0, viz.stderr[-3000:]
    import rerun as rr

    (rrd,) = (tmp_path / "viz").glob("*.rrd")
    entities = {c.entity_path for c in rr.chunk.RrdReader(str(rrd)).store().schema().component_columns()}
    assert {"/action", "/state", "/next.success"} <= entities, entities


def test_desktop_source_without_display_is_a_clear_error(cli_env, pi05_fc_ckpt, tmp_path):
    r = subprocess.run(
        _record_cmd(pi05_fc_ckpt, tmp_path / "x", episodes=1, keys="desktop"),
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode != 0
    assert "needs a display" in r.stderr and "key_source=terminal" in r.stderr
    # (LeRobot may log torchcodec's own load traceback; ours must not be there.)
    assert "KeySourceUnavailable" not in r.stderr and "flowcontrol/teleop/keys.py" not in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("flowcontrol_keyboard:")


def test_desktop_source_sees_presses_and_releases_under_xvfb(cli_env, system_programs, tmp_path):
    system_programs(Xvfb="xvfb", xdotool="xdotool")
    display = ":87"
    xvfb = subprocess.Popen(
        ["Xvfb", display, "-screen", "0", "640x480x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.0)
        env = cli_env(DISPLAY=display)
        code = (
            "import time\n"
            "from lerobot_flowcontrol.teleop.keys import DesktopKeySource\n"
            "s = DesktopKeySource(); s.start(); time.sleep(0.5); print('ready', flush=True)\n"
            "t = time.time(); log = []\n"
            "while time.time() - t < 3.0:\n"
            "    log.append(sorted(s.poll().held)); time.sleep(0.02)\n"
            "s.stop(); print('log', [x for i, x in enumerate(log) if i == 0 or x != log[i - 1]], flush=True)\n"
        )
        p = subprocess.Popen(
            [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
        assert "ready" in p.stdout.readline()
        for key in ("Left", "Up"):
            subprocess.run(["xdotool", "keydown", key], env=env, check=True)
            time.sleep(0.4)
            subprocess.run(["xdotool", "keyup", key], env=env, check=True)
            time.sleep(0.3)
        out, err = p.communicate(timeout=30)
        assert "['left']" in out and "['forward']" in out, (out, err)
        assert out.strip().endswith("[]]"), out  # released again: pynput sees key-up events
    finally:
        xvfb.terminate()
        xvfb.wait()
