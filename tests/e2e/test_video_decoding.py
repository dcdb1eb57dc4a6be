"""A camera recording through the plugin's teleop on the simulated Panda, decoded with torchcodec (issue
44): with the FFmpeg libraries that ``scripts/setup_system.sh`` installs, no dataset command falls back
to pyav or prints torchcodec's load traceback, and the training path's decoder reads the recorded
videos as pyav does."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from lerobot_stats_check import assert_stats_as_lerobot_computes
from torchcodec_check import SETUP_HINT, torchcodec_failures

from lerobot_flowcontrol.checkpoints import checkpoint_path
from lerobot_flowcontrol.data.steer_log import ADDED_FEATURES, ENV_STATE
from lerobot_flowcontrol.embodiment import PANDA

BIN = Path(sys.executable).parent


def test_camera_recording_decodes_with_torchcodec(cli_env, tmp_path):
    home = tmp_path / "lerobot_home"
    r = subprocess.run(
        [
            str(BIN / "lerobot-flowcontrol"),
            "record-sim",
            "--robot.type=flowcontrol_panda_sim",
            "--robot.task=two_block",
            "--robot.camera_names=[scene,wrist]",
            "--robot.image_size=32",
            "--robot.seed=3",
            "--teleop.type=flowcontrol_keyboard",
            f"--teleop.policy_path={checkpoint_path('two_block')}",
            "--teleop.key_source=scripted:left_arrow@0.1-0.6",
            # No --dataset.root: LeRobot 0.7 writes to $HF_LEROBOT_HOME/local/cams_<date>_<time>,
            # where the steering log has to find it.
            "--dataset.repo_id=local/cams",
            "--dataset.num_episodes=1",
            "--dataset.episode_time_s=1",
            "--dataset.reset_time_s=0",
            "--dataset.single_task=flow control",
            "--dataset.push_to_hub=false",
            "--dataset.video=true",
            "--play_sounds=false",
            f"--dataset.fps={PANDA.control_hz}",
            "--display_data=false",
        ],
        capture_output=True,
        text=True,
        env=cli_env(HF_LEROBOT_HOME=str(home)),
        cwd=tmp_path,
    )
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    (root,) = (home / "local").glob("cams_*")
    found = torchcodec_failures(out)
    assert not found, f"{found} in the recording's output: {SETUP_HINT}"
    assert f"steering features and success labels attached to {root}" in out

    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.import_utils import get_safe_default_video_backend

    # The backend lerobot-train picks by default (--dataset.video_backend).
    assert get_safe_default_video_backend() == "torchcodec", SETUP_HINT
    fast = LeRobotDataset("local/cams", root=root, video_backend="torchcodec")
    ref = LeRobotDataset("local/cams", root=root, video_backend="pyav")
    assert fast.meta.video_keys == ["observation.images.scene", "observation.images.wrist"]
    assert fast.num_frames == PANDA.control_hz  # 1 s at the control rate
    for i in (0, fast.num_frames // 2, fast.num_frames - 1):
        a, b = fast[i], ref[i]
        for key in fast.meta.video_keys:
            assert a[key].shape == b[key].shape == (3, 32, 32), key
            # The same decoded frame: the two decoders convert yuv420p to RGB alike up to rounding.
            np.testing.assert_allclose(a[key].numpy(), b[key].numpy(), atol=2 / 255, err_msg=(i, key))
    # And the steering log's features have LeRobot's stats, as in any recording through the teleop.
    assert_stats_as_lerobot_computes(root, [*ADDED_FEATURES, ENV_STATE], tmp_path)
