"""A crash while recording loses at most the episode in progress: ``lerobot-record`` with the
plugin's teleop on the simulated Panda, killed with SIGKILL during its third episode, then
``lerobot-flowcontrol recover``, ``lerobot-record --resume=true`` (ended with Ctrl-C) and
``select-successful``.

The oracles do not depend on how a loaded machine paced the wall-clock episodes: the simulation is
deterministic, so replaying a recovered episode's actions from its trial's seed must give its
observed states exactly, frame for frame (a lost, repeated or misplaced frame breaks the chain);
a recovered camera frame must be the frame at its place in LeRobot's own video file, decoded in
order; the steering features and labels must be the scripted keys'."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from lerobot_stats_check import assert_stats_as_lerobot_computes

from lerobot_flowcontrol.checkpoints import checkpoint_path
from lerobot_flowcontrol.data.steer_log import ADDED_FEATURES, ENV_STATE, EPISODES_FILE, JOURNAL_DIR

BIN = Path(sys.executable).parent
CAMERAS = ("observation.images.scene", "observation.images.wrist")


def _record_cmd(root: Path, episodes: int, cameras: bool, resume: bool = False) -> list[str]:
    return [
        str(BIN / "lerobot-record"),
        "--robot.type=flowcontrol_panda_sim",
        "--robot.image_size=32",
        *([] if cameras else ["--robot.camera_names=[]"]),
        "--teleop.type=flowcontrol_keyboard",
        f"--teleop.policy_path={checkpoint_path('two_block')}",
        # Early, so that an episode a loaded machine cuts short still holds them.
        "--teleop.key_source=scripted:left_arrow@0.1-0.5,y@0.6-0.9",
        "--dataset.repo_id=local/steered",
        f"--dataset.root={root}",
        f"--dataset.num_episodes={episodes}",
        "--dataset.episode_time_s=3",
        "--dataset.reset_time_s=0.3",
        "--dataset.single_task=put the block in the hole",
        "--dataset.push_to_hub=false",
        "--play_sounds=false",
        "--dataset.fps=15",
        *(["--resume=true"] if resume else []),
    ]


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    # One thread each: two recordings run side by side, and torch's spinning threads on a loaded
    # machine stretched a 15 ms tick to 400 ms, too few frames to hold the scripted keys.
    env.update(HF_HUB_OFFLINE="1", MUJOCO_GL="egl", PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    return env


def _load(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("local/steered", root=root, video_backend="pyav")


def _run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=600)


def _record_and_kill(run_until, root: Path, cameras: bool) -> str:
    """Record 4 episodes; SIGKILL once the second is journalled and the third has recorded 1 s."""
    r = run_until(
        _record_cmd(root, 4, cameras),
        "episode 1 journalled for crash recovery",
        _env(),
        root.parent,
        sig=signal.SIGKILL,
        after_s=1.0,
    )
    assert r.returncode == -signal.SIGKILL, r.stdout[-3000:]
    assert "Recording episode 2" in r.stdout, r.stdout[-3000:]
    return r.stdout


def _frames(ds, ep: int) -> list[dict]:
    start = int(ds.meta.episodes[ep]["dataset_from_index"])
    return [ds[i] for i in range(start, int(ds.meta.episodes[ep]["dataset_to_index"]))]


def _replays(ds, ep: int, trial: int) -> None:
    """The episode's actions, replayed in a fresh sim of its trial, give its states exactly."""
    from lerobot_flowcontrol.robots.config_flowcontrol_panda_sim import FlowControlPandaSimConfig
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim

    robot = FlowControlPandaSim(FlowControlPandaSimConfig(image_size=32, camera_names=[]))
    env = robot.make_env()
    try:
        obs, _ = env.reset(seed=robot.config.seed + trial)
        names = ds.features["action"]["names"]
        for i, frame in enumerate(_frames(ds, ep)):
            np.testing.assert_array_equal(
                obs["agent_pos"].astype(np.float32),
                frame["observation.state"].numpy(),
                err_msg=f"ep {ep} frame {i}",
            )
            action, _ = robot.env_action(dict(zip(names, frame["action"].numpy().tolist(), strict=True)))
            obs, *_ = env.step(action)
    finally:
        env.close()


def _decoded_in_order(video: Path) -> np.ndarray:
    import av

    with av.open(str(video)) as container:
        return np.stack([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])


def test_killed_recordings_keep_their_saved_episodes_and_resume(tmp_path, run_until):
    """A state-only and a camera recording killed in episode 3, side by side (each CLI's start-up is
    most of its time)."""
    roots = {"state": tmp_path / "state_steered", "cam": tmp_path / "cam_steered"}
    with ThreadPoolExecutor(2) as pool:
        for crash in [
            pool.submit(_record_and_kill, run_until, root, mode == "cam") for mode, root in roots.items()
        ]:
            crash.result()
    for mode, root in roots.items():
        # The crash LeRobot leaves: the data file has no footer, no episode metadata was written.
        with pytest.raises(pa.ArrowInvalid):
            pq.read_table(root / "data" / "chunk-000" / "file-000.parquet")
        assert not (root / "meta" / "episodes").exists()
        r = _run([str(BIN / "lerobot-flowcontrol"), "recover", str(root)])
        assert r.returncode == 0, r.stderr[-3000:]
        assert "recovered: 2 episodes" in r.stdout, r.stdout
        _check_recovered(mode, root)

    with ThreadPoolExecutor(2) as pool:
        # Recording on after the recovery, ended with Ctrl-C in its second episode (how most
        # sessions end): the one it saved is kept, the one in progress is not.
        resumes = {m: pool.submit(_resume_and_interrupt, run_until, root) for m, root in roots.items()}
        for mode, root in roots.items():
            resumes[mode].result()
            resumed = _load(root)
            assert resumed.num_episodes == 3 and "steer.active" in resumed.features
            assert not (root / JOURNAL_DIR).exists()
            resumed[resumed.num_frames - 1]  # the last frame loads
            labels = [json.loads(line) for line in (root / EPISODES_FILE).read_text().splitlines()]
            assert len(labels) == 3
            # Taken off before the resume and put back after: the stats cover all three episodes.
            assert_stats_as_lerobot_computes(root, [*ADDED_FEATURES, ENV_STATE], tmp_path / f"{mode}_stats")
        cmd = [str(BIN / "lerobot-flowcontrol"), "select-successful"]
        selects = {
            m: pool.submit(_run, [*cmd, str(root), str(root) + "_selected", "--stats", "dataset"])
            for m, root in roots.items()
        }
        for mode, root in roots.items():
            r = selects[mode].result()
            assert r.returncode == 0, r.stderr[-3000:]
            labels = [json.loads(line) for line in (root / EPISODES_FILE).read_text().splitlines()]
            kept = sum(x["success"] for x in labels)
            assert kept >= 1 and f"kept {kept} of 3 episodes" in r.stdout, r.stdout
            assert _load(Path(str(root) + "_selected")).num_episodes == kept


def _resume_and_interrupt(run_until, root: Path) -> str:
    r = run_until(
        _record_cmd(root, 4, "cam" in root.name, resume=True), "Recording episode 3", _env(), root.parent
    )
    # lerobot-record finalises the dataset on Ctrl-C and then exits with the KeyboardInterrupt.
    assert "Recording episode 3" in r.stdout, r.stdout[-3000:]
    assert "steering features and success labels attached" in r.stdout, r.stdout[-3000:]
    return r.stdout


# The scripted keys in control ticks at 15 fps: left held over ticks 2-7, "y" from tick 9.
LEFT_TICKS, MARK_TICK = range(2, 8), 9


def _check_recovered(mode: str, root: Path) -> None:
    aside = root.with_name(root.name + ".crashed")
    assert (aside / "data" / "chunk-000" / "file-000.parquet").is_file()  # nothing deleted
    ds = _load(root)
    assert ds.num_episodes == 2
    assert {k for k in ds.features if k.startswith("observation.images.")} == (
        set(CAMERAS) if mode == "cam" else set()
    )
    for k in (*ADDED_FEATURES, ENV_STATE):
        assert k in ds.features
    labels = [json.loads(line) for line in (root / EPISODES_FILE).read_text().splitlines()]
    assert [x["trials"] for x in labels] == [[0], [1]]
    offset, scripted = 0, 0
    for ep in range(2):
        frames = _frames(ds, ep)
        assert frames, f"episode {ep} is empty"
        _replays(ds, ep, trial=ep)
        assert [int(f["frame_index"]) for f in frames] == list(range(len(frames)))
        if len(frames) > MARK_TICK + 2:  # a first tick slowed by a loaded machine can cut an episode
            scripted += 1
            active = [bool(f["steer.active"]) for f in frames]
            assert [i for i, a in enumerate(active) if a and i < MARK_TICK] == list(LEFT_TICKS), active
            np.testing.assert_allclose(
                frames[LEFT_TICKS[0]]["steer.cartesian"].numpy(), [0, 0.1, 0], atol=1e-6
            )
            assert labels[ep]["label_source"] == "keys" and labels[ep]["success"], labels[ep]
        if mode == "cam":
            for cam in CAMERAS:
                decoded = _decoded_in_order(aside / "videos" / cam / "chunk-000" / "file-000.mp4")
                for i, frame in enumerate(frames):
                    image = np.round(frame[cam].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
                    np.testing.assert_array_equal(
                        image, decoded[offset + i], err_msg=f"ep {ep} frame {i} {cam}"
                    )
        offset += len(frames)
    assert scripted >= 1, "no recovered episode was long enough to hold the scripted keys"
