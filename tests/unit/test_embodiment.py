"""The embodiment seam: robots described once, and robots that do not fit refused loudly."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from lerobot.robots.so_follower import SO101FollowerConfig

from lerobot_flowcontrol.core.errors import EmbodimentMismatchError, FlowControlError
from lerobot_flowcontrol.embodiment import PANDA, Kinematics, embodiment_for_robot, get_embodiment
from lerobot_flowcontrol.robots.config_flowcontrol_tap import FlowControlTapConfig
from lerobot_flowcontrol.robots.flowcontrol_tap import FlowControlTap
from lerobot_flowcontrol.sim.lerobot_env import FlowControlPandaEnvConfig
from lerobot_flowcontrol.teleop.bus import BUS
from lerobot_flowcontrol.teleop.control_rate import check_control_rate
from lerobot_flowcontrol.teleop.keymaps import KeyState
from lerobot_flowcontrol.teleop.keys import ScriptedKeySource
from lerobot_flowcontrol.teleop.policy_source import KeyboardPolicySource, NoJointStateError
from lerobot_flowcontrol.teleop.user_action import KeyboardSteering

SO101_INNER = json.dumps({"type": "so101_follower", "port": "/dev/null"})


def _so101_observation() -> dict:
    """The real so101_follower's observation: its features, from the LeRobot class (never connected)."""
    from lerobot.robots.so_follower import SO101Follower

    robot = SO101Follower(SO101FollowerConfig(port="/dev/null"))
    return dict.fromkeys(robot.observation_features, 0.0)


def test_the_panda_is_described_once():
    assert PANDA.arm_dims == tuple(range(7)) and PANDA.gripper_dim == 7 and PANDA.action_dim == 8
    assert PANDA.state_names[-1] == "gripper.pos" and PANDA.action_names("joint_velocity")[0] == "joint1.vel"
    assert PANDA.action_names("joint_position") == PANDA.state_names
    with pytest.raises(EmbodimentMismatchError, match="torque"):
        PANDA.action_names("torque")
    with pytest.raises(EmbodimentMismatchError, match="unknown embodiment 'ur5'"):
        get_embodiment("ur5")


def test_kinematics_is_sized_by_the_model_and_checks_names():
    text = PANDA.urdf.text()
    four = Kinematics(text, PANDA.urdf_joints[:4], PANDA.ee_frame)
    assert four.n == 4 and four.jacobian(np.zeros(4)).shape == (6, 4)
    assert four.joint_velocities(np.zeros(4), np.array([0.0, 0.05, 0.0]), position_only=True).shape == (4,)
    with pytest.raises(EmbodimentMismatchError, match="no frame 'gripper_frame_link'"):
        Kinematics(text, PANDA.urdf_joints, "gripper_frame_link")
    with pytest.raises(EmbodimentMismatchError, match="no joints \\['shoulder_pan'\\]"):
        Kinematics(text, ("shoulder_pan",), PANDA.ee_frame)
    with pytest.raises(EmbodimentMismatchError, match="6 joint values for the 7 joints"):
        PANDA.kinematics().joint_velocities(np.zeros(6), np.zeros(3))


def test_an_so101_observation_is_a_clear_error_not_a_reshape():
    """The keyboard path on an SO-101 (6 scalars) used to raise 'cannot reshape array of size 6'."""
    obs = _so101_observation()
    with pytest.raises(EmbodimentMismatchError, match=r"no \['joint1.pos'.*it has \['shoulder_pan.pos'"):
        PANDA.joint_state(obs)
    with pytest.raises(EmbodimentMismatchError, match="7 arm joints .* 5 values"):
        KeyboardSteering(PANDA).user_action(np.zeros(5), 0.0, KeyState(frozenset({"left"})), horizon=4)
    src = KeyboardPolicySource(ScriptedKeySource(fps=PANDA.control_hz), KeyboardSteering(PANDA), horizon=4)
    BUS.publish(obs)
    try:
        with pytest.raises(EmbodimentMismatchError, match="shoulder_pan.pos"):
            src()
    finally:
        BUS.clear()
    with pytest.raises(NoJointStateError, match="flowcontrol_tap"):
        src()
    with pytest.raises(EmbodimentMismatchError, match="match no embodiment.*shoulder_pan.pos.*panda"):
        embodiment_for_robot(obs, obs)


def test_tap_refuses_a_robot_that_fits_no_embodiment_before_connecting_it():
    tap = FlowControlTap(FlowControlTapConfig(inner=SO101_INNER))
    with pytest.raises(EmbodimentMismatchError, match="shoulder_pan.pos") as err:
        tap.connect()
    assert "joint1.pos" in str(err.value) and isinstance(err.value, FlowControlError)
    assert not tap.is_connected
    panda = FlowControlTap(
        FlowControlTapConfig(inner=json.dumps({"type": "flowcontrol_panda_sim", "camera_names": []}))
    )
    try:
        panda.connect()
        assert panda.embodiment is PANDA
        panda.get_observation()
        assert BUS.latest().extras["embodiment"] == "panda"
    finally:
        panda.disconnect()
        BUS.clear()


def test_a_control_rate_other_than_the_embodiments_is_an_error_naming_both(tmp_path):
    check_control_rate(PANDA, argv=["lerobot-record", "--dataset.fps=15"])
    with pytest.raises(EmbodimentMismatchError, match="--dataset.fps is 30 fps.*15 Hz.*--dataset.fps=15"):
        check_control_rate(PANDA, argv=["lerobot-record", "--dataset.fps", "30"])
    with pytest.raises(EmbodimentMismatchError, match="--fps is 10 fps.*--fps=15"):
        check_control_rate(PANDA, argv=["lerobot-rollout", "--fps=10"])
    with pytest.raises(EmbodimentMismatchError, match="--fps is 30 fps"):  # lerobot-rollout's own default
        check_control_rate(PANDA, argv=["/venv/bin/lerobot-rollout", "--policy.path=x"])
    check_control_rate(PANDA, argv=["/venv/bin/lerobot-rollout", "--fps", "15"])
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps({"fps": 30}))
    with pytest.raises(EmbodimentMismatchError, match="the dataset at .* is 30 fps"):
        check_control_rate(PANDA, argv=[], dataset_root=tmp_path)
    with pytest.raises(EmbodimentMismatchError, match="--env.fps=30.*15 Hz"):
        FlowControlPandaEnvConfig(fps=30)


def test_checkpoints_saved_before_embodiments_act_for_the_panda():
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import load_policy

    path = checkpoint_path("two_block")
    assert "embodiment" not in json.loads((path / "config.json").read_text())
    policy, pre, _ = load_policy(str(path))
    assert policy.embodiment is PANDA
    # Default steered dims are the embodiment's arm dims: the gripper is not steered.
    seen = []

    def record(denoise_step, args, kwargs):
        seen.append(kwargs["x_t"].clone())
        return denoise_step(*args, **kwargs)

    target = policy.action_normalizer.unnormalize(torch.full((8,), 3.0))  # 3 in normalised units
    env_dim = policy.config.input_features["observation.environment_state"].shape[0]
    batch = pre(
        {"observation.state": torch.zeros(1, 8), "observation.environment_state": torch.zeros(1, env_dim)}
    )
    with policy.velocity_hook(record):
        policy.predict_action_chunk(batch, steer_action=target)
    x_init = seen[0][0, : policy.config.steering.tau]
    torch.testing.assert_close(x_init[:, :7], torch.full_like(x_init[:, :7], 3.0))
    assert not torch.isclose(x_init[:, 7], torch.tensor(3.0)).any()
