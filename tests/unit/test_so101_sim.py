"""The simulated SO-101: units, kinematics, the two_block task, the expert, and its LeRobot faces."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from lerobot_flowcontrol.core.errors import EmbodimentMismatchError, InvalidInputError
from lerobot_flowcontrol.embodiment import SO101, embodiment_for_robot
from lerobot_flowcontrol.sim.experts import run_expert_episode
from lerobot_flowcontrol.sim.lerobot_env import FlowControlSO101EnvConfig
from lerobot_flowcontrol.sim.mujoco_gl import mujoco
from lerobot_flowcontrol.sim.robots import so101
from lerobot_flowcontrol.sim.robots.so101 import START_Q_DEG, FlowControlSO101Env, SO101ExpertConfig
from lerobot_flowcontrol.sim.tasks import HOLE_HEIGHT


@pytest.fixture(scope="module")
def env():
    e = FlowControlSO101Env("two_block", obs_images=False)
    yield e
    e.close()


def _place(env, name, pos):
    a = env._obj_qadr[name]
    env.data.qpos[a : a + 3] = pos
    env.data.qpos[a + 3 : a + 7] = (1, 0, 0, 0)
    mujoco.mj_forward(env.model, env.data)


def _hold(env, steps):
    info = None
    for _ in range(steps):
        _, _, _, _, info = env.step(np.r_[env.q_cmd, 40.0])
    return info


def test_observation_and_action_are_so101_follower_units(env):
    obs, info = env.reset(seed=1)
    assert env.action_space.shape == (6,) and obs["agent_pos"].shape == (6,)
    np.testing.assert_allclose(obs["agent_pos"][:5], START_Q_DEG, atol=1e-4)  # degrees
    assert 0.0 <= obs["agent_pos"][5] <= 100.0
    # Limits in degrees from the URDF; a target beyond them is clipped there.
    kin = SO101.kinematics()
    np.testing.assert_allclose(env.q_high, np.rad2deg(kin.q_high), atol=1e-6)
    target = np.r_[np.asarray(START_Q_DEG) + [30.0, 0, 0, 0, 0], 40.0]
    for _ in range(30):
        obs, *_ = env.step(target)
    assert abs(obs["agent_pos"][0] - target[0]) < 1.0  # the position servo reaches it
    env.step(np.r_[[500.0, 0, 0, 0, 0], 40.0])
    assert env.q_cmd[0] == pytest.approx(env.q_high[0])
    with pytest.raises(InvalidInputError, match="6 entries"):
        env.step(np.zeros(8))
    with pytest.raises(InvalidInputError, match="NaN"):
        env.step(np.r_[np.full(5, np.nan), 0.0])


def test_gripper_closes_with_larger_values_and_the_grasp_site_is_pinocchios(env):
    env.reset(seed=2)
    _hold(env, 10)
    open_g = env.gripper
    for _ in range(15):
        env.step(np.r_[env.q_cmd, 100.0])
    assert env.gripper > open_g + 40  # 100 = closed, as so101_follower
    kin = so101.grasp_kinematics()
    np.testing.assert_allclose(kin.fk(SO101.joints_to_rad(env.q))[0], env.tcp_pos, atol=2e-3)


def test_reset_is_seeded(env):
    a = env.reset(seed=5)[0]["environment_state"]
    b = env.reset(seed=5)[0]["environment_state"]
    c = env.reset(seed=6)[0]["environment_state"]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_success_test_rejects_near_misses(env):
    env.reset(seed=0)
    hx, hy = env.fixtures["hole"]
    _place(env, "block_left", (hx + 0.045, hy, 0.01))  # just outside the ring
    assert not _hold(env, 10)["is_success"]
    _place(env, "block_left", (hx + 0.025, hy, HOLE_HEIGHT + 0.011))  # resting on a wall
    assert not _hold(env, 3)["is_success"]
    _place(env, "block_left", (hx + 0.004, hy - 0.003, 0.011))  # in the hole
    info = _hold(env, 3)
    assert info["is_success"] and info["placed"] == "left"


@pytest.mark.parametrize("left_prob", [0.0, 1.0])
def test_the_expert_picks_and_places_the_chosen_block(env, left_prob):
    cfg = SO101ExpertConfig(left_prob=left_prob, careful_place=True)
    side = "left" if left_prob else "right"
    for seed in (11, 12):
        r = run_expert_episode(env, seed, cfg, noise=0.08)
        assert r["success"], r["info"]
        assert r["choice"]["block"] == side
        assert r["info"]["reached"] == f"block_{side}" and r["info"]["placed"] == side


def test_doing_nothing_fails(env):
    env.reset(seed=3)
    info = _hold(env, env._max_episode_steps)
    assert not info["is_success"] and info["reached"] == ""


def test_cameras_render_and_the_gym_ids_resolve():
    cfg = FlowControlSO101EnvConfig(image_size=48)
    e = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    obs, _ = e.reset(seed=0)
    assert set(obs["pixels"]) == {"front", "wrist"}
    assert obs["pixels"]["front"].shape == (48, 48, 3) and obs["pixels"]["front"].std() > 5
    assert cfg.features["agent_pos"].shape == (6,)
    assert cfg.features["environment_state"].shape == obs["environment_state"].shape
    e.close()


def test_bad_env_options_fail_clearly():
    with pytest.raises(InvalidInputError, match="tasks two_block"):
        FlowControlSO101Env("cup_stack")
    with pytest.raises(InvalidInputError, match="unknown cameras"):
        FlowControlSO101Env(cameras=("scene",))
    with pytest.raises(InvalidInputError, match=r"--env.fps.*30"):
        FlowControlSO101EnvConfig(fps=15)
    with pytest.raises(InvalidInputError, match="episode_length must be 1..600"):
        FlowControlSO101EnvConfig(episode_length=601)
    with pytest.raises(InvalidInputError, match="q0"):
        FlowControlSO101Env(obs_images=False).reset(seed=0, options={"q0": [0.0, 1.0]})


def test_the_sim_robot_has_the_real_so101_followers_features_and_caps_steps():
    from lerobot.robots.so_follower import SO101Follower, SO101FollowerConfig

    from lerobot_flowcontrol.robots.config_flowcontrol_so101_sim import FlowControlSO101SimConfig
    from lerobot_flowcontrol.robots.flowcontrol_so101_sim import FlowControlSO101Sim

    real = SO101Follower(SO101FollowerConfig(port="unused"))
    robot = FlowControlSO101Sim(FlowControlSO101SimConfig(image_size=32, max_relative_target=2.0))
    scalars = {k for k, v in robot.observation_features.items() if v is float}
    assert scalars == {k for k, v in real.observation_features.items() if v is float}
    assert robot.action_features.keys() == real.action_features.keys()
    assert (
        embodiment_for_robot(robot.observation_features, robot.action_features, "flowcontrol_so101_sim")
        is SO101
    )
    robot.connect()
    try:
        obs = robot.get_observation()
        goal = {k: obs[k] for k in robot.action_features}
        goal["shoulder_pan.pos"] += 20.0
        sent = robot.send_action(goal)
        assert sent["shoulder_pan.pos"] == pytest.approx(
            obs["shoulder_pan.pos"] + 2.0
        )  # capped as the real arm
        assert obs["front"].shape == (32, 32, 3)
    finally:
        robot.disconnect()
    # A per-motor cap as so101_follower takes it (motor names, no ".pos").
    caps = {
        "shoulder_pan": 1.0,
        "shoulder_lift": 5.0,
        "elbow_flex": 5.0,
        "wrist_flex": 5.0,
        "wrist_roll": 5.0,
        "gripper": 5.0,
    }
    robot = FlowControlSO101Sim(
        FlowControlSO101SimConfig(image_size=32, camera_names=[], max_relative_target=caps)
    )
    robot.connect()
    try:
        obs = robot.get_observation()
        goal = {k: obs[k] + 20.0 for k in robot.action_features}
        sent = robot.send_action(goal)
        assert sent["shoulder_pan.pos"] == pytest.approx(obs["shoulder_pan.pos"] + 1.0)
        assert sent["elbow_flex.pos"] == pytest.approx(obs["elbow_flex.pos"] + 5.0)
    finally:
        robot.disconnect()
    assert FlowControlSO101SimConfig(max_relative_target=3).max_relative_target == 3.0
    with pytest.raises(InvalidInputError, match="exactly the motors"):
        FlowControlSO101SimConfig(max_relative_target={"shoulder_pan.pos": 1.0})
    with pytest.raises(EmbodimentMismatchError, match="use_degrees"):
        FlowControlSO101SimConfig(use_degrees=False)
    with pytest.raises(InvalidInputError, match="camera_names"):
        FlowControlSO101SimConfig(camera_names=["scene"])


def _so101_robot_and_teleop(policy_path, key_source="scripted:", seed=0):
    from lerobot_flowcontrol.robots.config_flowcontrol_so101_sim import FlowControlSO101SimConfig
    from lerobot_flowcontrol.robots.flowcontrol_so101_sim import FlowControlSO101Sim
    from lerobot_flowcontrol.teleoperators.config_flowcontrol_keyboard import FlowControlKeyboardConfig
    from lerobot_flowcontrol.teleoperators.flowcontrol_keyboard import FlowControlKeyboard

    robot = FlowControlSO101Sim(FlowControlSO101SimConfig(image_size=32, camera_names=[]))
    teleop = FlowControlKeyboard(
        FlowControlKeyboardConfig(policy_path=str(policy_path), key_source=key_source, seed=seed)
    )
    robot.connect()
    return robot, teleop


def test_a_panda_policy_on_the_so101_is_refused_before_anything_moves():
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.teleop.bus import BUS

    robot, teleop = _so101_robot_and_teleop(checkpoint_path("two_block"))
    try:
        # The Panda's policy runs at 15 Hz: its rate check speaks first when the runner is at 30.
        teleop.connect()
        robot.get_observation()
        q_cmd = robot.env.q_cmd.copy()
        with pytest.raises(EmbodimentMismatchError, match="panda embodiment.*robot is the so101"):
            teleop.get_action()
        np.testing.assert_array_equal(robot.env.q_cmd, q_cmd)  # no target was sent
        assert robot._steps_in_trial == 0
    finally:
        robot.disconnect()
        teleop.disconnect()
        BUS.clear()


@pytest.mark.parametrize("keys", ["scripted:", "scripted:left_arrow@0-1.2"])
def test_the_shipped_so101_policy_steers_left_through_the_teleop(keys):
    """Same seed, same torch seed: without keys the policy heads right (its preferred block); with
    "left" held for 1.2 s the gripper ends up toward the left block (after 1.5 s)."""
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.teleop.bus import BUS

    # Torch seed 1: a first chunk of the policy's preferred (right) mode; seed 6 would go left alone.
    robot, teleop = _so101_robot_and_teleop(checkpoint_path("so101_two_block"), keys, seed=1)
    try:
        teleop.connect()
        y0 = robot.env.tcp_pos[1]
        active = []
        for _ in range(45):
            robot.get_observation()
            robot.send_action(teleop.get_action())
            active.append(BUS.latest_steering().keys.active)  # what the policy's key source read
        dy = robot.env.tcp_pos[1] - y0
        if keys == "scripted:":
            assert not any(active) and dy < -0.03, dy
        else:
            assert any(active) and dy > 0.03, dy
    finally:
        robot.disconnect()
        teleop.disconnect()
        BUS.clear()


@pytest.mark.slow  # closed-loop episodes: in `make test`, not the unit loop
def test_the_shipped_so101_checkpoint_succeeds_and_a_left_press_takes_it_left():
    """Seeded closed loop on the env: the autonomous policy places a block; "left" held (the
    checkpoint's tau 16, partial noising) until the gripper is 2 cm from the left block sideways
    takes it left."""
    import torch

    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import (
        load_policy,
        press_left_until_near_left_block,
        run_episode,
    )

    torch.set_num_threads(1)
    policy, pre, post = load_policy(str(checkpoint_path("so101_two_block")))
    assert policy.config.embodiment == "so101" and policy.config.steering.tau == 16
    assert policy.config.steering.mode == "partial" and policy.config.steering.gamma == 0.3
    env = FlowControlSO101Env("two_block", obs_images=False)
    seeds = range(500100, 500106)
    auto = [run_episode(policy, pre, post, env, s) for s in seeds]
    left = [
        run_episode(policy, pre, post, env, s, operator=press_left_until_near_left_block()) for s in seeds
    ]
    assert sum(r.success for r in auto) >= 5, [(r.seed, r.reached) for r in auto]
    n_auto = sum(r.reached == "block_left" for r in auto)
    # 55 of 60 place left on results.md's seeds (the checkpoint's partial noising); all reach it.
    assert all(r.reached == "block_left" for r in left), [(r.seed, r.reached) for r in left]
    n_left = sum(r.placed == "left" for r in left)
    assert n_left >= 5 and n_left > n_auto, [(r.seed, r.reached, r.placed) for r in left]


def test_the_taps_inner_config_reads_json_and_what_draccus_makes_of_it():
    from lerobot_flowcontrol.robots.config_flowcontrol_tap import FlowControlTapConfig

    as_json = FlowControlTapConfig(inner='{"type": "flowcontrol_so101_sim", "image_size": 32}')
    # lerobot-record's draccus reads --robot.inner='{...}' as YAML and passes the dict's repr on.
    as_repr = FlowControlTapConfig(inner="{'type': 'flowcontrol_so101_sim', 'image_size': 32}")
    for cfg in (as_json, as_repr):
        assert cfg.inner_type == "flowcontrol_so101_sim" and cfg.inner_config().image_size == 32
    with pytest.raises(InvalidInputError, match="the JSON of a robot config"):
        FlowControlTapConfig(inner="so101_follower").inner_config()
    with pytest.raises(InvalidInputError, match='needs a "type"'):
        FlowControlTapConfig(inner='{"port": "/dev/ttyACM0"}').inner_config()


def test_the_drawn_meshes_are_the_urdfs_lightened_not_moved():
    """Vertex clustering keeps each mesh's extent (within a grid cell) and cuts its triangles."""
    spec = mujoco.MjSpec.from_string(so101.urdf_text())
    path = spec.meshes[0].file
    verts, faces = so101.read_stl(path)
    light_v, light_f = so101.decimate(verts, faces, so101.MESH_CELL)
    assert len(light_f) < len(faces) / 3 and light_f.max() < len(light_v)
    np.testing.assert_allclose(light_v.min(0), verts.min(0), atol=so101.MESH_CELL)
    np.testing.assert_allclose(light_v.max(0), verts.max(0), atol=so101.MESH_CELL)
    env = FlowControlSO101Env("two_block", obs_images=False)
    assert env.model.nmesh == len(spec.meshes) and env.model.mesh_facenum.sum() < 30_000
    assert (env.model.geom_contype[env.model.geom_type == mujoco.mjtGeom.mjGEOM_MESH] == 0).all()
