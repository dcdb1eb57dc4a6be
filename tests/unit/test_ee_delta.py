"""End-effector-delta actions (``ee_delta``, LIBERO's 7-D layout): the embodiment's layout, the
key direction as the user action (no IK), the Panda sim and robot applying deltas through their
own IK, and the whole path wired through a real policy whose flow has zero velocity."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_flowcontrol.core import SteeringConfig
from lerobot_flowcontrol.core.errors import EmbodimentMismatchError, InvalidInputError
from lerobot_flowcontrol.embodiment import EE_DELTA, PANDA, SO101
from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv
from lerobot_flowcontrol.teleop import KeyboardPolicySource, KeyboardSteering, KeyboardSteeringConfig
from lerobot_flowcontrol.teleop.keymaps import KeyState
from lerobot_flowcontrol.teleop.keys import ScriptedKeySource

HZ = PANDA.control_hz


def test_the_layout_is_libero_s_seven_dims():
    layout = PANDA.action_layout(EE_DELTA)
    assert layout.names == (
        "delta_x",
        "delta_y",
        "delta_z",
        "delta_wx",
        "delta_wy",
        "delta_wz",
        "gripper.pos",
    )
    assert (layout.dim, layout.arm_dims, layout.gripper_dim) == (7, (0, 1, 2, 3, 4, 5), 6)
    assert not layout.is_joint_space and PANDA.action_layout().space == "joint_velocity"
    assert PANDA.action_layout("joint_velocity").names[0] == "joint1.vel"
    with pytest.raises(EmbodimentMismatchError, match="so101 embodiment's"):
        SO101.action_layout(EE_DELTA)


def test_the_key_direction_is_the_user_action():
    ks = KeyboardSteering(PANDA, KeyboardSteeringConfig(action_space=EE_DELTA, speed=0.12))
    q = np.asarray(PANDA.home)
    inp = ks.user_action(q, 0.0, KeyState(frozenset({"left"})), horizon=4)
    want = np.r_[0.0, 0.12 / HZ, 0.0, 0.0, 0.0, 0.0]  # +y over one control period, no rotation
    assert inp.action.shape == (4, 7) and inp.dims == [0, 1, 2, 3, 4, 5]
    assert np.allclose(inp.action[:, :6], want) and np.all(inp.action[:, 6] == 0.0)
    # Unlike the joint spaces, the action does not depend on the joints.
    other = ks.user_action(q + 0.3, 0.0, KeyState(frozenset({"left"})), horizon=4)
    assert np.array_equal(other.action, inp.action)
    grip = ks.user_action(q, 0.0, KeyState(frozenset({"gripper_close"})), horizon=2)
    assert grip.dims == [6] and np.all(grip.action[:, 6] == 1.0) and np.all(grip.action[:, :6] == 0)


def test_the_env_applies_deltas_through_its_own_ik():
    env = FlowControlPandaEnv("two_block", obs_images=False, action_mode=EE_DELTA)
    assert env.action_space.shape == (7,)
    env.reset(seed=0)
    p0, r0 = env.tcp_pos, env.tcp_rot
    for _ in range(HZ):  # 1 s at 0.1 m/s toward +y
        env.step(np.r_[0.0, 0.1 / HZ, 0.0, 0.0, 0.0, 0.0, 0.0])
    moved = env.tcp_pos - p0
    assert abs(moved[1] - 0.1) < 0.01 and abs(moved[0]) < 0.005 and abs(moved[2]) < 0.005
    assert np.allclose(env.tcp_rot, r0, atol=0.02)  # no rotation asked, none made
    # A rotation delta turns the hand about the base z axis (and the TCP stays put).
    p1 = env.tcp_pos
    for _ in range(HZ):
        env.step(np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 0.3 / HZ, 0.0])
    turned = np.arctan2(env.tcp_rot[1, 0], env.tcp_rot[0, 0]) - np.arctan2(r0[1, 0], r0[0, 0])
    assert abs((turned + np.pi) % (2 * np.pi) - np.pi - 0.3) < 0.05
    assert np.linalg.norm(env.tcp_pos - p1) < 0.01
    with pytest.raises(InvalidInputError, match="ee_delta action has 7 entries"):
        env.step(np.zeros(8))
    with pytest.raises(InvalidInputError, match="action_mode"):
        FlowControlPandaEnv("two_block", obs_images=False, action_mode="ee_pose")


def test_the_scripted_expert_acts_in_deltas_and_succeeds():
    from lerobot_flowcontrol.sim.experts import ExpertConfig, run_expert_episode

    env = FlowControlPandaEnv("two_block", obs_images=False, action_mode=EE_DELTA)
    actions = []
    res = run_expert_episode(
        env,
        3,
        ExpertConfig(careful_place=True),
        noise=0.08,
        push_prob=1.0,
        on_step=lambda o, a, i: actions.append(a),
    )
    assert res["success"] and res["push"] is not None
    a = np.asarray(actions)
    assert a.shape[1] == 7 and np.abs(a[:, :3]).max() <= 0.5 / HZ + 1e-6


def test_the_sim_robot_takes_delta_features():
    from lerobot_flowcontrol.robots.config_flowcontrol_panda_sim import FlowControlPandaSimConfig
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim

    robot = FlowControlPandaSim(
        FlowControlPandaSimConfig(action_mode=EE_DELTA, camera_names=[], image_size=64)
    )
    assert list(robot.action_features) == list(PANDA.action_layout(EE_DELTA).names)
    robot.connect()
    try:
        robot.get_observation()
        y0 = robot.env.tcp_pos[1]
        act = dict.fromkeys(robot.action_features, 0.0) | {"delta_y": 0.005}
        for _ in range(10):
            robot.send_action(act)
            robot.get_observation()
        assert abs(robot.env.tcp_pos[1] - y0 - 0.05) < 0.008
    finally:
        robot.disconnect()
    with pytest.raises(InvalidInputError, match="--robot.action_mode must be one of"):
        FlowControlPandaSimConfig(action_mode="ee_pose")


def _zero_velocity_ee_policy(tmp_path):
    """A real smallflow_fc acting in ee_delta whose flow has zero velocity (the chunk is its initial
    condition), saved with real processors built from action statistics."""
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_flowcontrol.experiments.rollouts import load_policy
    from lerobot_flowcontrol.policies.smallflow_fc.configuration_smallflow_fc import SmallFlowFCConfig
    from lerobot_flowcontrol.policies.smallflow_fc.modeling_smallflow_fc import SmallFlowFCPolicy

    torch.manual_seed(0)
    cfg = SmallFlowFCConfig(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (8,)),
            "observation.environment_state": PolicyFeature(FeatureType.ENV, (16,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))},
        device="cpu",
        width=32,
        depth=1,
        keyboard_action_space=EE_DELTA,
        steering=SteeringConfig(tau=8),
    )
    policy = SmallFlowFCPolicy(cfg)
    with torch.no_grad():
        policy.model.out.weight.zero_()
        policy.model.out.bias.zero_()
    lim = np.r_[np.full(3, 0.3 / HZ), np.full(3, 1.0 / HZ), 1.0]
    stats = {
        "observation.state": {"mean": torch.zeros(8), "std": torch.ones(8)},
        "observation.environment_state": {"mean": torch.zeros(16), "std": torch.ones(16)},
        "action": {"q01": torch.tensor(-lim).float(), "q99": torch.tensor(lim).float()},
    }
    stats["action"]["q01"][6] = 0.0
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["keyboard_action_space"] == EE_DELTA
    return load_policy(str(tmp_path))


def test_zero_velocity_flow_executes_the_keys_delta(tmp_path):
    """Keys -> user action (no IK) -> the policy's own normaliser -> the initial condition ->
    an unchanged (here: zero-velocity) flow -> unnormalised -> the env's IK: the executed actions
    are the key's delta and the TCP moves at the key's speed."""
    from lerobot_flowcontrol.experiments.rollouts import observation_batch

    policy, pre, post = _zero_velocity_ee_policy(tmp_path)
    assert policy.action_layout.space == EE_DELTA
    env = FlowControlPandaEnv("two_block", obs_images=False, action_mode=EE_DELTA)
    obs, _ = env.reset(seed=1)
    keys = ScriptedKeySource.parse("left_arrow@0-2", fps=HZ)
    src = KeyboardPolicySource(
        keys, KeyboardSteering(PANDA, KeyboardSteeringConfig(action_space=EE_DELTA)), 8
    )
    policy.steering_source = src
    policy.reset()
    torch.manual_seed(0)
    y0, executed = env.tcp_pos[1], []
    for _ in range(HZ):
        a = post(policy.select_action(pre(observation_batch(obs, env)))).squeeze(0).numpy()
        executed.append(a)
        obs, *_ = env.step(a)
    policy.steering_source = None
    key = np.r_[0.0, PANDA.key_speed / HZ, 0.0, 0.0, 0.0, 0.0]
    assert np.allclose(np.asarray(executed)[:, :6], key, atol=1e-6)
    assert abs(env.tcp_pos[1] - y0 - PANDA.key_speed) < 0.01


def test_a_policy_and_env_in_different_spaces_is_refused(tmp_path):
    from lerobot_flowcontrol.experiments.rollouts import run_episode

    policy, pre, post = _zero_velocity_ee_policy(tmp_path)
    with pytest.raises(InvalidInputError, match="acts in ee_delta but the env in joint_velocity"):
        run_episode(policy, pre, post, FlowControlPandaEnv("two_block", obs_images=False), seed=0)


def test_the_teleop_acts_in_the_checkpoint_s_space(tmp_path):
    from lerobot_flowcontrol.teleoperators.flowcontrol_keyboard import policy_action_space

    (tmp_path / "config.json").write_text(
        json.dumps({"type": "smallflow_fc", "keyboard_action_space": EE_DELTA})
    )
    assert policy_action_space(str(tmp_path)) == EE_DELTA
    with pytest.raises(EmbodimentMismatchError, match="acts in ee_delta: leave the flag out"):
        policy_action_space(str(tmp_path), "joint_velocity")
    (tmp_path / "config.json").write_text(json.dumps({"type": "smallflow_fc"}))
    assert policy_action_space(str(tmp_path)) == "joint_velocity"
    assert policy_action_space(str(tmp_path), EE_DELTA) == EE_DELTA


def test_an_unset_action_space_follows_the_action_width(tmp_path):
    """A policy trained on ee_delta demos without --policy.keyboard_action_space: its 7-D actions
    fit only ee_delta on the Panda, so it steers in ee_delta; a width that fits no space names the flag."""
    from types import SimpleNamespace

    from lerobot_flowcontrol.policies.common import policy_action_space_for
    from lerobot_flowcontrol.teleoperators.flowcontrol_keyboard import policy_action_space

    def cfg(dim, space=None):
        return SimpleNamespace(
            keyboard_action_space=space, output_features={"action": PolicyFeature(FeatureType.ACTION, (dim,))}
        )

    assert policy_action_space_for(PANDA, cfg(7)) == EE_DELTA
    assert policy_action_space_for(PANDA, cfg(8)) == "joint_velocity"
    assert policy_action_space_for(PANDA, cfg(8, "joint_position")) == "joint_position"
    with pytest.raises(EmbodimentMismatchError, match="--policy.keyboard_action_space"):
        policy_action_space_for(PANDA, cfg(5))
    saved = {"type": "smallflow_fc", "output_features": {"action": {"type": "ACTION", "shape": [7]}}}
    (tmp_path / "config.json").write_text(json.dumps(saved))
    assert policy_action_space(str(tmp_path)) == EE_DELTA


SHIPPED_EE_SEEDS = range(500000, 500008)
SHIPPED_EE_AUTONOMOUS_SUCCESS = 8  # measured on the shipped weights; re-measure when retrained


@pytest.mark.slow  # closed-loop episodes: in `make test`, not the unit loop
def test_the_shipped_ee_delta_policy_succeeds_and_follows_a_left_press():
    """The shipped ``two_block_ee`` checkpoint (smallflow_fc on ee_delta demos): its seeded autonomous
    success count, and a left press (at 0.2 m/s: at the Panda's 0.1 m/s this policy follows less,
    docs/smallflow-model-card.md) reaching left where it alone goes right."""
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import (
        load_policy,
        press_left_until_near_left_block,
        run_episode,
    )

    torch.set_num_threads(1)
    policy, pre, post = load_policy(str(checkpoint_path("two_block_ee")))
    assert policy.action_layout.space == EE_DELTA
    env = FlowControlPandaEnv("two_block", obs_images=False, action_mode=EE_DELTA)
    res = [run_episode(policy, pre, post, env, s) for s in SHIPPED_EE_SEEDS]
    assert sum(r.success for r in res) == SHIPPED_EE_AUTONOMOUS_SUCCESS, [(r.seed, r.success) for r in res]
    policy.config.steering.tau = 8
    steering = KeyboardSteering(PANDA, KeyboardSteeringConfig(action_space=EE_DELTA, speed=0.2))
    seeds = range(500100, 500106)
    alone = [run_episode(policy, pre, post, env, s) for s in seeds]
    left = [
        run_episode(policy, pre, post, env, s, operator=press_left_until_near_left_block(), steering=steering)
        for s in seeds
    ]
    n_alone, n_left = (sum(r.reached == "block_left" for r in rs) for rs in (alone, left))
    assert n_left >= 4 and n_left > n_alone, (n_alone, n_left)
