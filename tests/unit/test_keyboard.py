"""Keyboard steering: IK, key sources, the teleop wiring through the real classes, lerobot-record."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lerobot_flowcontrol.embodiment import PANDA, IKConfig
from lerobot_flowcontrol.sim.robots.panda import HOME_Q
from lerobot_flowcontrol.teleop import (
    DesktopKeySource,
    KeyboardSteering,
    KeyboardSteeringConfig,
    KeySourceUnavailable,
    KeyState,
    ScriptedKeySource,
    TerminalKeySource,
    make_key_source,
)

BIN = Path(sys.executable).parent

POSES = [
    HOME_Q,
    HOME_Q + np.array([0.3, 0.2, -0.2, 0.3, 0.1, -0.2, 0.4]),
    HOME_Q + np.array([-0.5, 0.4, 0.3, 0.5, -0.3, 0.3, -0.6]),
]


@pytest.fixture(scope="session")
def identity_flow_ckpt(tmp_path_factory, pi05_fc_ckpt):
    """A tiny pi05_fc whose action output projection is zero: velocity 0, so the output is the IC."""
    from lerobot_flowcontrol.policies.pi05_fc.modeling_pi05_fc import PI05FCPolicy
    from lerobot_flowcontrol.policies.tiny import tiny_pi_models

    out = tmp_path_factory.mktemp("identity") / "pi05_fc_identity"
    with tiny_pi_models():
        policy = PI05FCPolicy.from_pretrained(pi05_fc_ckpt)
        with torch.no_grad():
            policy.model.action_out_proj.weight.zero_()
            policy.model.action_out_proj.bias.zero_()
        policy.save_pretrained(out)
    # The processors and their artifacts (the tokenizer directory LeRobot 0.7 saves beside them).
    for f in pi05_fc_ckpt.iterdir():
        if f.is_dir():
            shutil.copytree(f, out / f.name, dirs_exist_ok=True)
        elif f.name.startswith("policy_"):
            shutil.copy2(f, out / f.name)
    return out


def _sim_and_teleop(policy_path, key_source, seed=0):
    from lerobot_flowcontrol.robots.config_flowcontrol_panda_sim import FlowControlPandaSimConfig
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim
    from lerobot_flowcontrol.teleoperators.config_flowcontrol_keyboard import FlowControlKeyboardConfig
    from lerobot_flowcontrol.teleoperators.flowcontrol_keyboard import FlowControlKeyboard

    robot = FlowControlPandaSim(FlowControlPandaSimConfig(image_size=32))
    teleop = FlowControlKeyboard(
        FlowControlKeyboardConfig(policy_path=str(policy_path), key_source=key_source, seed=seed)
    )
    robot.connect()
    teleop.connect()
    return robot, teleop


@pytest.mark.parametrize("q", POSES)
@pytest.mark.parametrize("v", [(0.1, 0, 0), (0, 0.1, 0), (0, 0, -0.1), (0.05, -0.05, 0.05)])
def test_ik_realises_the_cartesian_command(q, v):
    kin = PANDA.kinematics()
    qdot = kin.joint_velocities(q, np.array(v))
    twist = kin.jacobian(q) @ qdot
    np.testing.assert_allclose(twist[:3], v, atol=0.01)  # damping costs a few percent at most
    np.testing.assert_allclose(twist[3:], 0, atol=0.02)  # orientation held
    # The effect on the forward kinematics over a short step matches too.
    dt = 0.02
    p0, _ = kin.fk(q)
    p1, _ = kin.fk(q + qdot * dt)
    np.testing.assert_allclose((p1 - p0) / dt, v, atol=0.012)


def test_ik_respects_limits_and_stays_bounded_at_singularities():
    kin = PANDA.kinematics()
    # Keep commanding motion for 20 s at 15 Hz: integrated joints never leave their limits.
    for v in ([0.3, 0.3, 0.3], [-0.3, 0.2, -0.3], [0.0, -0.4, 0.0]):
        q = HOME_Q.copy()
        for _ in range(300):
            qdot = kin.joint_velocities(q, np.array(v))
            assert np.all(np.abs(qdot) <= kin.v_max + 1e-9)
            q = q + qdot / 15
            assert np.all(q >= kin.q_low - 1e-6) and np.all(q <= kin.q_high + 1e-6)
    fast = kin.joint_velocities(HOME_Q, np.array([5.0, 0, 0]))  # far too fast
    assert np.all(np.abs(fast) <= kin.v_max + 1e-9)
    singular = np.zeros(7)
    singular[3] = -0.07  # arm stretched straight up: a singular pose
    for v in ([0, 0, 0.2], [0.2, 0, 0], [0, 0.2, 0]):
        qd = kin.joint_velocities(singular, np.array(v))
        assert np.isfinite(qd).all() and np.all(np.abs(qd) <= kin.v_max + 1e-9)
    with pytest.raises(ValueError, match="NaN"):
        kin.joint_velocities(HOME_Q, np.array([np.nan, 0, 0]))
    small = PANDA.kinematics(IKConfig(damping=0.001))
    assert np.isfinite(small.joint_velocities(singular, np.array([0, 0, 0.2]))).all()


def test_key_states_and_scripted_source():
    src = ScriptedKeySource.parse("left_arrow@0-0.2,w@0.1-0.3,c@0.25-0.4,y@0.4-0.5", fps=10)
    states = [src.poll() for _ in range(6)]
    np.testing.assert_allclose(states[0].direction, [0, 1, 0])
    np.testing.assert_allclose(states[1].direction, [0, 1 / np.sqrt(2), 1 / np.sqrt(2)])
    assert states[2].direction[2] == 1 and states[3].gripper == 1.0 and states[3].active
    assert states[4].mark is True and not states[5].active
    src.reset_clock()
    assert src.poll().direction[1] == 1
    assert KeyState(frozenset({"left", "right"})).direction.tolist() == [0, 0, 0]  # cancelling keys
    with pytest.raises(ValueError, match="KEY@START-END"):
        ScriptedKeySource.parse("left_arrow:0-1", fps=10)
    ijkl = make_key_source("scripted:j@0-1", fps=PANDA.control_hz, keymap="ijkl")
    assert ijkl.poll().direction[1] == 1


def test_unusable_sources_say_which_to_pick(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(KeySourceUnavailable, match="needs a display"):
        DesktopKeySource().start()
    with pytest.raises(KeySourceUnavailable, match="not a TTY"):
        TerminalKeySource().start()  # pytest's stdin is not a terminal
    with pytest.raises(KeySourceUnavailable, match="scripted"):
        make_key_source("auto", fps=PANDA.control_hz)
    with pytest.raises(ValueError, match="unknown key source"):
        make_key_source("joystick", fps=PANDA.control_hz)
    with pytest.raises(ValueError, match="unknown keymap"):
        make_key_source("terminal", fps=PANDA.control_hz, keymap="dvorak")


def test_user_action_for_velocity_and_position_policies():
    keys = KeyState(frozenset({"left", "gripper_close"}))
    vel = KeyboardSteering(PANDA).user_action(HOME_Q, 0.0, keys, horizon=4)
    assert vel.action.shape == (4, 8) and vel.dims == [0, 1, 2, 3, 4, 5, 6, 7]
    assert np.allclose(vel.action[:, 7], 1.0) and np.allclose(vel.action[0], vel.action[3])
    pos = KeyboardSteering(PANDA, KeyboardSteeringConfig(action_space="joint_position")).user_action(
        HOME_Q, 0.0, keys, horizon=4
    )
    np.testing.assert_allclose(
        pos.action[:, :7] - HOME_Q, np.arange(1, 5)[:, None] / 15 * vel.action[0, :7], atol=1e-6
    )
    assert KeyboardSteering(PANDA).user_action(HOME_Q, 0.0, KeyState(), horizon=4) is None
    with pytest.raises(ValueError, match="action_space"):
        KeyboardSteeringConfig(action_space="torque")


def test_left_key_reaches_the_robot_through_ik_and_the_normaliser(tiny, identity_flow_ckpt):
    robot, teleop = _sim_and_teleop(identity_flow_ckpt, "scripted:left_arrow@0-10")
    kin = PANDA.kinematics()
    p0 = robot.env.tcp_pos.copy()
    n_steps = teleop.policy.config.n_action_steps
    for t in range(16):
        obs = robot.get_observation()
        q = np.array([obs[f"joint{i}.pos"] for i in range(1, 8)])
        if t % n_steps == 0:
            expected = kin.joint_velocities(q, np.array([0.0, 0.1, 0.0]))  # IK at the chunk's first state
        action = teleop.get_action()
        got = np.array([action[f"joint{i}.vel"] for i in range(1, 8)])
        # Zero flow: the executed steered steps are exactly the IK user action in robot units.
        np.testing.assert_allclose(got, expected, atol=1e-5)
        robot.send_action(action)
    dy = robot.env.tcp_pos[1] - p0[1]
    commanded = 0.1 * 16 / 15
    assert 0.6 * commanded < dy < 1.1 * commanded, dy  # moved left (+y) by about the commanded amount
    robot.disconnect()
    teleop.disconnect()


def test_no_key_gives_the_noise_path(tiny, identity_flow_ckpt):
    robot, teleop = _sim_and_teleop(identity_flow_ckpt, "scripted:", seed=3)
    noise = torch.normal(0.0, 1.0, size=(1, 16, 32), generator=torch.Generator().manual_seed(3))
    torch.manual_seed(3)  # what the first chunk's noise is drawn from
    expected = teleop.policy.action_normalizer.unnormalize(noise[0, :8, :8]).numpy()
    for t in range(8):
        robot.get_observation()
        action = teleop.get_action()
        got = np.array([action[n] for n in list(action)])
        np.testing.assert_allclose(got, expected[t], atol=1e-5)
        robot.send_action(action)
    assert teleop.policy.last_steering_diagnostics is None
    robot.disconnect()


def test_policy_configured_key_source_steers_without_the_teleop(tiny, identity_flow_ckpt):
    """What lerobot-rollout uses: --policy.key_source=... on the policy itself."""
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_flowcontrol.policies.pi05_fc.modeling_pi05_fc import PI05FCPolicy
    from lerobot_flowcontrol.robots.config_flowcontrol_panda_sim import FlowControlPandaSimConfig
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim

    policy = PI05FCPolicy.from_pretrained(identity_flow_ckpt)
    policy.config.key_source = "scripted:left_arrow@0-10"
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(identity_flow_ckpt))
    robot = FlowControlPandaSim(FlowControlPandaSimConfig(image_size=32))
    robot.connect()
    obs = robot.get_observation()
    batch = {
        f"observation.images.{c}": torch.from_numpy(obs[c]).permute(2, 0, 1)[None].float() / 255
        for c in ("scene", "wrist")
    }
    batch["observation.state"] = torch.tensor(
        [[obs[f"joint{i}.pos"] for i in range(1, 8)] + [obs["gripper.pos"]]]
    )
    batch["task"] = ["put the block in the hole"]
    policy.reset()
    a = policy.select_action(pre(batch))
    d = policy.last_steering_diagnostics
    assert d is not None and a.shape == (1, 8)
    torch.testing.assert_close(d.alignment, torch.ones(1))  # zero flow keeps the IC exactly
    robot.disconnect()
