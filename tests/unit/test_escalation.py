"""Escalation (steering.escalation): it rises while the arm does not go where the key asks, falls
once it does, keeps its level across a short release, drops on a reversal, and never touches a
chunk sampled without a key."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lerobot_flowcontrol.core.config import EscalationConfig, SteeringConfig
from lerobot_flowcontrol.teleop.escalation import Escalation
from lerobot_flowcontrol.teleop.keymaps import KeyState

HZ = 15
LEFT = np.array([0.0, 0.1, 0.0])  # what "left" asks at the Panda's key speed, m/s
_DEFAULT = EscalationConfig()
# The first tick of a press that measures the arm's motion: when the window has filled.
FIRST_MEASURED = round(_DEFAULT.window_s * HZ)


def _ticks_to_top(rise_s: float) -> int:
    """Ticks of a press the arm does not follow that take the default level to the top: the
    window fills, then the pressure rises for ``rise_s`` (and a tick of slack)."""
    return round((_DEFAULT.window_s + rise_s) * HZ) + 2


TO_TOP = _ticks_to_top(_DEFAULT.rise_s)  # a press soon after another; a calm press is faster


def _run(esc: Escalation, ticks: int, velocity, tcp_speed=0.0, start=None):
    tcp = np.zeros(3) if start is None else start
    levels = []
    for _ in range(ticks):
        tcp = tcp + np.asarray(velocity) / max(np.linalg.norm(velocity), 1e-9) * tcp_speed / HZ
        levels.append(esc.update(tcp, velocity))
    return levels, tcp


def _a_recent_press(esc: Escalation) -> None:
    """A press the arm followed, released 1 s ago (less than calm_s): the next press is not calm."""
    _run(esc, 6, LEFT, tcp_speed=0.1)
    _run(esc, HZ, np.zeros(3))
    assert esc.level == 0.0


def test_the_level_rises_in_steps_while_the_arm_does_not_follow():
    esc = Escalation(EscalationConfig(), HZ)
    _a_recent_press(esc)
    levels, _ = _run(esc, TO_TOP, LEFT, tcp_speed=0.0)  # held, the arm does not move
    assert levels[0] == 0.0
    assert sorted(set(levels)) == [0.0, 1 / 3, 2 / 3, 1.0]
    assert levels == sorted(levels) and levels[-1] == 1.0
    # Full after rise_s of measured disagreement, not before the window has filled.
    assert levels.index(1.0) >= FIRST_MEASURED + round(_DEFAULT.rise_s * HZ) - 1
    # A tap (an operator's 0.3-0.7 s) soon after another, held against an arm that does not move,
    # is a correction: it does not reach the top by itself.
    assert levels[round(0.7 * HZ) - 1] < 1.0


def test_a_press_after_a_calm_spell_rises_fast():
    """The episode's first press, or one after calm_s with no key: the person watched the arm go
    the wrong way and disagrees with it."""
    assert _DEFAULT.calm_rise_s < _DEFAULT.rise_s
    calm_top = _ticks_to_top(_DEFAULT.calm_rise_s)
    assert calm_top < TO_TOP - 2
    esc = Escalation(EscalationConfig(), HZ)
    levels, _ = _run(esc, calm_top, LEFT)  # the episode's first press
    assert levels[-1] == 1.0
    assert levels.index(1.0) >= FIRST_MEASURED + round(_DEFAULT.calm_rise_s * HZ) - 1
    # After a spell of calm_s with no key, fast again; after less, at rise_s.
    for released_s, top in ((_DEFAULT.calm_s, True), (_DEFAULT.calm_s - 0.5, False)):
        esc = Escalation(EscalationConfig(), HZ)
        _a_recent_press(esc)
        _run(esc, round(released_s * HZ) - HZ, np.zeros(3))
        levels, _ = _run(esc, calm_top, LEFT)
        assert (levels[-1] == 1.0) is top, released_s
    # A slow rise for every press is one setting away.
    esc = Escalation(EscalationConfig(calm_rise_s=_DEFAULT.rise_s), HZ)
    assert _run(esc, calm_top, LEFT)[0][-1] < 1.0
    with pytest.raises(Exception, match="calm_s"):
        EscalationConfig(calm_s=0.0)


def test_the_level_falls_once_the_arm_follows():
    esc = Escalation(EscalationConfig(), HZ)
    _, tcp = _run(esc, TO_TOP, LEFT, tcp_speed=0.0)
    to_zero = round((_DEFAULT.window_s + _DEFAULT.fall_s) * HZ) + 2
    levels, _ = _run(esc, to_zero, LEFT, tcp_speed=0.1, start=tcp)  # now moving left at the key speed
    assert levels[-1] == 0.0 and levels[0] > 0.0


def test_a_short_release_keeps_the_level_and_a_long_one_lets_it_fall():
    esc = Escalation(EscalationConfig(memory_s=1.0), HZ)
    _run(esc, TO_TOP, LEFT)
    before = esc.level
    released, _ = _run(esc, 8, np.zeros(3))  # ~0.5 s, as an operator's tap
    assert released[-1] == before == 1.0
    released, _ = _run(esc, 30, np.zeros(3))
    assert released[-1] == 0.0


def test_pressing_the_opposite_way_drops_the_level():
    esc = Escalation(EscalationConfig(), HZ)
    _run(esc, TO_TOP, LEFT)
    assert esc.level == 1.0
    # Dropped to 0 by the reversal, then one tick of rise at the press's (calm) rate: the arm at
    # rest does not follow the new key either.
    assert esc.update(np.zeros(3), -LEFT) < 1.0
    assert 0.0 < esc.pressure <= 1 / (_DEFAULT.calm_rise_s * HZ) + 1e-9


def test_disabled_escalation_stays_at_zero():
    esc = Escalation(EscalationConfig(enabled=False), HZ)
    levels, _ = _run(esc, 30, LEFT)
    assert set(levels) == {0.0}


def test_the_level_sets_k_and_the_key_speed():
    cfg = EscalationConfig(max_perturb_steps=6, max_speed_scale=2.0)
    assert [cfg.perturb_steps_at(lv, 0) for lv in (0.0, 1 / 3, 2 / 3, 1.0)] == [0, 2, 4, 6]
    with pytest.raises(Exception, match="follow_ratio"):
        EscalationConfig(follow_ratio=0.0)
    assert cfg.perturb_steps_at(1 / 3, 4) == 4  # never below the configured K
    assert cfg.speed_scale_at(1.0) == 2.0 and cfg.speed_scale_at(0.0) == 1.0
    assert SteeringConfig(escalation={"enabled": False}).escalation.enabled is False
    with pytest.raises(Exception, match="max_speed_scale"):
        EscalationConfig(max_speed_scale=0.5)


def test_keyboard_steering_speeds_up_and_re_plans_with_the_level():
    from lerobot_flowcontrol.embodiment import get_embodiment
    from lerobot_flowcontrol.sim.robots.panda import HOME_Q
    from lerobot_flowcontrol.teleop.user_action import KeyboardSteering, KeyboardSteeringConfig

    emb = get_embodiment("panda")
    steering = KeyboardSteering(emb, KeyboardSteeringConfig(escalation=EscalationConfig()))
    keys = KeyState(frozenset({"left"}))
    first = steering.user_action(HOME_Q, 0.04, keys, 8)
    assert first.level == 0.0 and first.signature == keys.held
    for _ in range(TO_TOP):  # the joints never move: the arm does not follow
        inp = steering.user_action(HOME_Q, 0.04, keys, 8)
    assert inp.level == 1.0 and inp.signature == (keys.held, 1.0)
    np.testing.assert_allclose(inp.cartesian, EscalationConfig().speed_scale_at(1.0) * first.cartesian)
    grip = steering.user_action(HOME_Q, 0.04, KeyState(frozenset({"gripper_close"})), 8)
    assert grip.level == 0.0  # a gripper key alone is not escalated (its target is absolute)
    assert steering.user_action(HOME_Q, 0.04, keys, 8, ticks=0).level == 1.0  # same tick: no time
    steering.reset()
    assert steering.level == 0.0

    def no_fk(q):
        raise AssertionError("forward kinematics ran with no key held")

    steering.kin.fk = no_fk  # the control loop with no key held pays nothing for escalation
    assert steering.user_action(HOME_Q, 0.04, KeyState(), 8) is None


@pytest.fixture(scope="module")
def shipped():
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import load_policy

    return load_policy(str(checkpoint_path("two_block")))


def _batch(policy, pre):
    from lerobot_flowcontrol.experiments.rollouts import observation_batch, policy_env_kwargs
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    env = FlowControlPandaEnv(task="two_block", **policy_env_kwargs(policy))
    obs, _ = env.reset(seed=3)
    batch = pre(observation_batch(obs, env))
    env.close()
    return batch


def test_escalation_changes_no_chunk_sampled_without_a_key(shipped):
    policy, pre, _ = shipped
    batch = _batch(policy, pre)
    chunks = []
    for enabled in (True, False):
        policy.config.steering.escalation = EscalationConfig(enabled=enabled)
        policy.steering_source = lambda obs: None  # a key source with no key held
        torch.manual_seed(0)
        chunks.append(policy.predict_action_chunk(dict(batch)))
        policy.steering_source = None
    policy.config.steering.escalation = EscalationConfig()
    torch.manual_seed(0)
    from lerobot_flowcontrol.policies.steerable import FlowSteeringMixin

    parent = super(FlowSteeringMixin, policy).predict_action_chunk(dict(batch))
    assert torch.equal(chunks[0], chunks[1]) and torch.equal(chunks[0], parent)


def test_a_chunk_at_a_level_is_sampled_with_its_k(shipped):
    policy, pre, _ = shipped
    batch = _batch(policy, pre)
    u = torch.zeros(8, policy.action_dim)
    u[:, 1] = 0.5
    cfg = policy.config.steering
    k_at = cfg.escalation.perturb_steps_at(2 / 3, 0)
    assert 0 < k_at < cfg.escalation.max_perturb_steps
    out = {}
    for name, level, k in (("level 2/3", 2 / 3, 0), ("K", 0.0, k_at), ("level 0", 0.0, 0)):
        cfg.perturb_steps = k
        policy.set_steering(u, level=level)
        torch.manual_seed(0)
        out[name] = policy.predict_action_chunk(dict(batch))
        out[name + " K"] = policy.steering_state.last_perturb_steps
        policy.clear_steering()
    cfg.perturb_steps = 0
    assert out["level 2/3 K"] == k_at and out["level 0 K"] == 0
    assert torch.equal(out["level 2/3"], out["K"])
    assert not torch.equal(out["level 2/3"], out["level 0"])


def test_a_joint_position_policy_escalates_by_the_key_speed_not_k():
    """The push adds the user action per pushed step; an absolute position would be overshot."""
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import load_policy, observation_batch, policy_env_kwargs
    from lerobot_flowcontrol.sim.robots.so101 import FlowControlSO101Env

    policy, pre, _ = load_policy(str(checkpoint_path("so101_two_block")))
    assert policy.action_layout.space == "joint_position"
    env = FlowControlSO101Env("two_block", **policy_env_kwargs(policy))
    obs, _ = env.reset(seed=3)
    batch = pre(observation_batch(obs, env))
    env.close()
    u = torch.as_tensor(np.tile(env.q, (policy.config.steering.tau, 1)), dtype=torch.float32)
    u = torch.cat([u, torch.zeros(len(u), policy.action_dim - u.shape[1])], dim=1)
    policy.set_steering(u, level=1.0)
    policy.predict_action_chunk(batch)
    policy.clear_steering()
    assert policy.steering_state.last_perturb_steps == policy.config.steering.perturb_steps


def test_a_press_is_judged_on_the_motion_since_it_began():
    """The arm rushing the other way before the press does not count against the press."""
    esc = Escalation(EscalationConfig(), HZ)
    _run(esc, 10, np.zeros(3))  # no key
    tcp = np.zeros(3)
    for _ in range(10):  # moving right fast, no key held
        tcp = tcp - LEFT / HZ * 3
        esc.update(tcp, np.zeros(3))
    # The press: from now on the arm follows at the key speed; the level never rises.
    levels, _ = _run(esc, 15, LEFT, tcp_speed=0.1, start=tcp)
    assert set(levels) == {0.0}


def test_a_reading_several_ticks_apart_measures_over_the_ticks_that_passed():
    """A policy that reads the keys once per chunk (RTC): following motion is still following."""
    per_tick, per_chunk = Escalation(EscalationConfig(), HZ), Escalation(EscalationConfig(), HZ)
    tcp = np.zeros(3)
    for i in range(24):
        tcp = tcp + LEFT / HZ  # the arm follows at the key speed
        per_tick.update(tcp, LEFT)
        if i % 4 == 3:
            per_chunk.update(tcp, LEFT, ticks=4)
    assert per_tick.level == per_chunk.level == 0.0
    assert per_chunk.following_speed == pytest.approx(0.1)
    assert per_chunk.update(tcp, LEFT, ticks=0) == 0.0  # the same tick again: nothing changes
