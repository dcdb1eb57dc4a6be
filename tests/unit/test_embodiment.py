"""The embodiment seam: robots described once, and robots that do not fit refused loudly."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from lerobot.robots.so_follower import SO101FollowerConfig

from lerobot_flowcontrol.core.errors import EmbodimentMismatchError, FlowControlError
from lerobot_flowcontrol.embodiment import PANDA, SO101, Kinematics, embodiment_for_robot, get_embodiment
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


def test_a_panda_policy_on_an_so101_observation_is_a_clear_error_not_a_reshape():
    """The Panda's keyboard path on an SO-101 (6 scalars) used to raise 'cannot reshape array of size 6'."""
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
    assert embodiment_for_robot(obs, obs, "so101_follower") is SO101
    bimanual = {f"{side}_{k}": v for side in ("left", "right") for k, v in obs.items()}
    with pytest.raises(
        EmbodimentMismatchError, match="match no embodiment.*left_shoulder_pan.pos.*panda.*so101"
    ):
        embodiment_for_robot(bimanual, bimanual, "bi_so_follower")


def test_tap_refuses_a_robot_that_fits_no_embodiment_before_connecting_it():
    """Real LeRobot robot classes, built but never connected (no hardware here)."""
    import lerobot.robots.bi_so_follower  # noqa: F401  (registers the type, as lerobot-record's imports do)

    arm = {"port": "/dev/null"}
    bimanual = json.dumps({"type": "bi_so_follower", "left_arm_config": arm, "right_arm_config": arm})
    tap = FlowControlTap(FlowControlTapConfig(inner=bimanual))
    with pytest.raises(EmbodimentMismatchError, match="left_shoulder_pan.pos") as err:
        tap.connect()
    assert "joint1.pos" in str(err.value) and isinstance(err.value, FlowControlError)
    assert not tap.is_connected
    # The SO-101's features with its joints in LeRobot's -100..100 range instead of degrees.
    raw = FlowControlTap(
        FlowControlTapConfig(
            inner=json.dumps({"type": "so101_follower", "port": "/dev/null", "use_degrees": False})
        )
    )
    with pytest.raises(
        EmbodimentMismatchError,
        match='so101_follower robot has use_degrees=False.*deg: set "use_degrees": true',
    ):
        raw.connect()
    with pytest.raises(
        EmbodimentMismatchError,
        match=r"match no embodiment.*shoulder_pan.pos.*needs one of \(panda: observation \['joint1.pos'",
    ):
        FlowControlTap(FlowControlTapConfig(inner=SO101_INNER, embodiment="panda")).connect()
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
    with pytest.raises(EmbodimentMismatchError, match="--dataset.fps is 30 fps"):  # lerobot-record's default
        check_control_rate(PANDA, argv=["/venv/bin/lerobot-record", "--robot.type=flowcontrol_panda_sim"])
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps({"fps": 30}))
    with pytest.raises(EmbodimentMismatchError, match="the dataset at .* is 30 fps"):
        check_control_rate(PANDA, argv=[], dataset_root=tmp_path)
    with pytest.raises(EmbodimentMismatchError, match="--env.fps is 30 fps.*15 Hz.*--env.fps=15"):
        FlowControlPandaEnvConfig(fps=30)


def test_checkpoints_saved_before_embodiments_act_for_the_panda(tmp_path):
    import shutil

    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import load_policy

    # The shipped two_block as it was saved before policies named their embodiment.
    path = tmp_path / "two_block"
    shutil.copytree(checkpoint_path("two_block"), path)
    cfg = json.loads((path / "config.json").read_text())
    del cfg["embodiment"]
    (path / "config.json").write_text(json.dumps(cfg))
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


def test_so101_kinematics_from_the_urdf_in_degrees():
    kin = SO101.kinematics()
    assert kin.n == 5
    # The upstream SO-ARM100 "new calib" URDF's FK (LeRobot's docs use it).
    np.testing.assert_allclose(kin.fk(np.zeros(5))[0], [0.3914, 0.0, 0.2265], atol=2e-4)
    np.testing.assert_allclose(
        kin.fk(np.array([0.3, -0.5, 0.7, 0.2, 0.1]))[0], [0.30403, -0.08287, 0.13785], atol=1e-5
    )
    # Degrees at the boundary, with a calibration offset carried by the embodiment.
    np.testing.assert_allclose(SO101.joints_to_rad([90.0, 0, 0, 0, -45.0]), [np.pi / 2, 0, 0, 0, -np.pi / 4])
    shifted = dataclasses.replace(SO101, zero_offsets=(10.0, 0, 0, 0, 0))
    np.testing.assert_allclose(shifted.joints_to_rad([10.0, 0, 0, 0, 0]), np.zeros(5), atol=1e-12)
    np.testing.assert_allclose(shifted.joints_from_rad(np.zeros(5)), [10.0, 0, 0, 0, 0])


def test_so101_fk_agrees_with_mujoco_on_the_same_urdf():
    from lerobot_flowcontrol.sim.mujoco_gl import mujoco

    spec = mujoco.MjSpec.from_string(SO101.urdf.text())
    spec.compiler.fusestatic = False  # keep gripper_frame_link, the frame Pinocchio uses
    model = spec.compile()
    data = mujoco.MjData(model)
    kin = SO101.kinematics()
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(kin.q_low, kin.q_high)
        for name, v in zip(SO101.urdf_joints, q, strict=True):
            data.qpos[model.joint(name).qposadr[0]] = v
        mujoco.mj_kinematics(model, data)
        body = model.body(SO101.ee_frame).id
        p, rot = kin.fk(q)
        np.testing.assert_allclose(data.xpos[body], p, atol=1e-9)
        np.testing.assert_allclose(data.xmat[body].reshape(3, 3), rot, atol=1e-9)


def test_so101_keys_give_joint_targets_in_degrees_that_move_the_gripper_frame_and_stop_at_limits():
    steering = KeyboardSteering(SO101)
    assert steering.action_space == "joint_position" and steering.speed == 0.05
    kin = SO101.kinematics()
    q_deg = np.array([0.0, -30.0, 40.0, 60.0, 0.0])
    left = KeyState(frozenset({"left"}))
    inp = steering.user_action(q_deg, 20.0, left, horizon=6)
    assert inp.action.shape == (6, 6) and inp.dims == [0, 1, 2, 3, 4]
    assert np.all(inp.action[:, 5] == 20.0)  # the gripper holds its 0-100 position
    # Joint targets after 1..6 control periods at 30 Hz: the frame moves +y, about 5 cm/s.
    p0 = kin.fk(SO101.joints_to_rad(q_deg))[0]
    p6 = kin.fk(SO101.joints_to_rad(inp.action[-1, :5]))[0]
    dy = (p6 - p0)[1] / (6 / SO101.control_hz)
    assert 0.035 < dy < 0.055 and abs((p6 - p0)[0]) < 0.01
    close = steering.user_action(q_deg, 20.0, KeyState(frozenset({"gripper_close"})), horizon=2)
    assert close.dims == [5] and np.all(close.action[:, 5] == 100.0)  # 100 = closed
    # Held at a joint limit: the target stays at the limit (and never NaN), also at a singular pose.
    at_limit = np.rad2deg(kin.q_high) - 1e-9
    for q in (at_limit, np.zeros(5)):
        for keys in (left, KeyState(frozenset({"up", "forward"}))):
            a = steering.user_action(q, 0.0, keys, horizon=8).action[:, :5]
            assert np.isfinite(a).all()
            # (float32 actions: within a thousandth of a degree)
            assert np.all(a <= np.rad2deg(kin.q_high) + 1e-3) and np.all(a >= np.rad2deg(kin.q_low) - 1e-3)


@pytest.mark.parametrize("emb", [PANDA, SO101])
def test_an_action_space_is_found_by_its_action_names(emb):
    for space in emb.action_spaces:
        assert emb.action_space_of(emb.action_names(space)) == space
    assert emb.action_space_of(list(reversed(emb.action_names(emb.action_spaces[0])))) is None
