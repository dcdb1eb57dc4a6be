"""Steering outside the keyboard teleop: the key source reads the policy's own observation
(``lerobot-eval``), the env publishes its scene for a simulated operator, ``two_block``'s target,
one key source per robot, and the robots' steering log (``lerobot-rollout`` recordings)."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
import torch

from lerobot_flowcontrol.checkpoints import checkpoint_path
from lerobot_flowcontrol.core.errors import InvalidInputError, SteeringUnavailableError
from lerobot_flowcontrol.embodiment import PANDA
from lerobot_flowcontrol.experiments.rollouts import load_policy, observation_batch
from lerobot_flowcontrol.sim.operators import OperatorKeySource, SimulatedOperator, parse_operator_spec
from lerobot_flowcontrol.sim.robots import make_task
from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv
from lerobot_flowcontrol.teleop import (
    KeyboardPolicySource,
    KeyboardSteering,
    NoJointStateError,
    ScriptedKeySource,
)
from lerobot_flowcontrol.teleop.bus import BUS


@pytest.fixture
def clean_bus():
    BUS.clear()
    yield
    BUS.clear()


@pytest.fixture(scope="module")
def two_block():
    return load_policy(checkpoint_path("two_block"))


@contextlib.contextmanager
def _steered(policy, seed):
    """A fresh two_block scene, and the policy steered by a held left key for the block's duration."""
    env = FlowControlPandaEnv("two_block", obs_images=False)
    obs, _ = env.reset(seed=seed)
    src = _left_source(policy.config.steering.tau)
    policy.steering_source = src
    try:
        policy.reset()
        yield env, obs, src
    finally:
        policy.steering_source = None


def _left_source(horizon=8):
    keys = ScriptedKeySource.parse("left_arrow@0-5", fps=PANDA.control_hz)
    return KeyboardPolicySource(keys, KeyboardSteering(PANDA), horizon=horizon)


def test_two_block_target_counts_only_that_block():
    task = make_task("two_block", target="left")
    hole = np.array([0.55, 0.0])
    far = (np.array([0.55, 0.3, 0.01]), np.array([1.0, 0, 0, 0]))
    inside = (np.array([0.55, 0.0, 0.01]), np.array([1.0, 0, 0, 0]))
    left_in = {"block_left": inside, "block_right": far}
    right_in = {"block_left": far, "block_right": inside}
    assert task.evaluate(left_in, {"hole": hole}, {})["is_success"]
    assert not task.evaluate(right_in, {"hole": hole}, {})["is_success"]
    assert make_task("two_block").evaluate(right_in, {"hole": hole}, {})["is_success"]  # any
    assert not make_task("two_block", target="right").evaluate(left_in, {"hole": hole}, {})["is_success"]
    with pytest.raises(InvalidInputError, match="any, left, right"):
        make_task("two_block", target="up")
    with pytest.raises(InvalidInputError, match="five_block task's target must be one of any"):
        make_task("five_block", target="left")


def test_env_target_flag_is_checked_at_parse():
    from lerobot_flowcontrol.sim.lerobot_env import FlowControlPandaEnvConfig, FlowControlSO101EnvConfig

    assert FlowControlPandaEnvConfig(target="left").gym_kwargs["target"] == "left"
    assert FlowControlSO101EnvConfig(target="right").gym_kwargs["publish_to_bus"]
    with pytest.raises(InvalidInputError, match="--env.target must be one of any, left, right"):
        FlowControlPandaEnvConfig(target="middle")
    with pytest.raises(InvalidInputError, match="--env.target=left"):
        FlowControlPandaEnvConfig(task="marker_bowl", target="left")


def test_robot_target_sets_the_trials_success_and_is_checked_at_parse():
    """--robot.target: a recording steered toward one block is labelled by that block alone."""
    from lerobot_flowcontrol.robots.config_flowcontrol_panda_sim import FlowControlPandaSimConfig
    from lerobot_flowcontrol.robots.config_flowcontrol_so101_sim import FlowControlSO101SimConfig
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim
    from lerobot_flowcontrol.robots.flowcontrol_so101_sim import FlowControlSO101Sim

    for cls, cfg in (
        (FlowControlPandaSim, FlowControlPandaSimConfig(target="left", camera_names=[])),
        (FlowControlSO101Sim, FlowControlSO101SimConfig(target="left", camera_names=[])),
    ):
        env = cls(cfg).make_env()
        env.reset(seed=0)
        objects = env.objects()
        objects["block_right"] = (
            np.r_[env.fixtures["hole"][:2], objects["block_right"][0][2]],
            objects["block_right"][1],
        )
        verdict = env.task.evaluate(objects, env.fixtures, {})
        assert verdict["placed"] == "right" and not verdict["is_success"]  # right is not the target
        objects["block_left"], objects["block_right"] = objects["block_right"], env.objects()["block_right"]
        assert env.task.evaluate(objects, env.fixtures, {})["is_success"]
    with pytest.raises(InvalidInputError, match="--robot.target must be one of any, left, right"):
        FlowControlPandaSimConfig(target="middle")
    with pytest.raises(InvalidInputError, match="--robot.target=left"):
        FlowControlPandaSimConfig(task="marker_bowl", target="left")
    with pytest.raises(InvalidInputError, match="--robot.target must be one of"):
        FlowControlSO101SimConfig(target="up")


def test_the_operator_target_is_the_envs_word():
    assert parse_operator_spec("operator:expert,target=right") == ("expert", {"target": "right"})
    with pytest.raises(InvalidInputError, match="now target="):
        parse_operator_spec("operator:expert,goal=left")
    op = SimulatedOperator("expert")
    assert (
        op._target_object(FlowControlPandaEnv("two_block", obs_images=False, target="right")) == "block_right"
    )
    assert op._target_object(FlowControlPandaEnv("two_block", obs_images=False)) == "block_left"


def test_the_key_source_reads_the_policys_own_observation_when_nothing_publishes(clean_bus, two_block):
    """lerobot-eval: no robot publishes; the source gets observation.state back in robot units from
    the policy's normalised batch, and steers from it as from the robot's joints."""
    policy, pre, _ = two_block
    with _steered(policy, seed=4) as (env, obs, src):
        batch = pre(observation_batch(obs, env))
        seen = policy.source_observation(batch)["observation.state"]
        np.testing.assert_allclose(seen[0].numpy(), obs["agent_pos"], atol=1e-5)
        policy.select_action(batch)
        assert src.last_input is not None and src.last_keys.active
        exact = KeyboardSteering(PANDA).user_action(
            env.q.copy(), float(env.gripper), src.last_keys, policy.config.steering.tau
        )
        np.testing.assert_allclose(src.last_input.action, exact.action, atol=1e-4)
        # Nothing to read the joints from: a clear error, not an unsteered policy.
        with pytest.raises(NoJointStateError, match="no joint state"):
            src({})


def test_a_steered_batch_is_refused_before_the_keys_are_read(clean_bus, two_block):
    policy, pre, _ = two_block
    with _steered(policy, seed=1) as (env, obs, src):
        one = observation_batch(obs, env)
        two = {k: torch.cat([v, v]) if torch.is_tensor(v) else v * 2 for k, v in one.items()}
        with pytest.raises(SteeringUnavailableError, match="--eval.batch_size=1"):
            policy.select_action(pre(two))
        assert src.keys._t == 0.0  # no key was read
        policy.steering_source = None
        policy.reset()
        assert policy.select_action(pre(two)).shape[0] == 2  # unsteered batches are LeRobot's as ever


def test_reset_restarts_the_sources_schedule(clean_bus, two_block):
    policy, pre, _ = two_block
    with _steered(policy, seed=2) as (env, obs, src):
        for _ in range(3):
            policy.select_action(pre(observation_batch(obs, env)))
        assert src.keys._t == pytest.approx(3 / PANDA.control_hz)
        policy.reset()  # lerobot-eval and lerobot-rollout reset the policy at each episode
        assert src.keys._t == 0.0


def test_the_env_publishes_its_scene_for_an_operator_but_not_the_joints(clean_bus):
    env = FlowControlPandaEnv("two_block", obs_images=False, target="left", publish_to_bus=True)
    obs, _ = env.reset(seed=3)
    pub = BUS.latest()
    assert pub.extras["env"] is env and pub.extras["embodiment"] == "panda" and "q" not in pub.extras
    np.testing.assert_array_equal(pub.extras["environment_state"], obs["environment_state"])
    src = OperatorKeySource(SimulatedOperator("expert"), fps=PANDA.control_hz)
    for _ in range(3):
        src.poll()  # reads the env from the bus (would raise OperatorNeedsSimError without it)
        obs, *_ = env.step(np.zeros(PANDA.action_dim))
    assert src.step == 3 and BUS.latest().seq > pub.seq
    quiet = FlowControlPandaEnv("two_block", obs_images=False)
    BUS.clear()
    quiet.reset(seed=3)
    assert BUS.latest() is None  # only envs asked to (lerobot-eval's) publish


def test_a_robots_tick_pairs_its_observation_with_the_key_reading(clean_bus, tmp_path):
    """The simulated robot logs one entry per observation, with the reading the policy's key source
    published last (the keys held, also in a tick the policy did not poll them)."""
    from lerobot_flowcontrol.data.steer_log import SteerRecorder
    from lerobot_flowcontrol.robots import FlowControlPandaSimConfig
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim

    robot = FlowControlPandaSim(FlowControlPandaSimConfig(task="two_block", camera_names=[], seed=0))
    robot.recorder = SteerRecorder(PANDA.action_dim, root=str(tmp_path / "ds"))
    src = _left_source()
    robot.connect()
    try:
        zero = dict.fromkeys(robot.action_features, 0.0)
        obs = robot.get_observation()
        src(None)  # reads the joints from the bus, publishes its reading
        robot.send_action(zero)
        robot.send_action(zero)  # a second action on the same observation: still one tick
        robot.get_observation()
        robot.send_action(zero)  # the key source was not polled this tick: the keys are still held
        BUS.publish_steering(type(src.last_keys)(), None)  # released
        robot.get_observation()
        robot.send_action(zero)
        log = robot.recorder.log.entries
        assert len(log) == 3
        assert log[0]["active"] and log[0]["user_action"] != [0.0] * PANDA.action_dim
        assert log[0]["state"] == pytest.approx([obs[k] for k in robot.state_names])
        assert log[1]["active"] and log[1]["trial"] == 0
        assert not log[2]["active"] and log[2]["user_action"] == [0.0] * PANDA.action_dim
    finally:
        robot.disconnect()  # no dataset at the root: a warning, nothing raised


def _steering_tap(tmp_path, key_source="scripted:left_arrow@0-1"):
    from lerobot_flowcontrol.robots.config_flowcontrol_tap import FlowControlTapConfig
    from lerobot_flowcontrol.robots.flowcontrol_tap import FlowControlTap

    inner = '{"type": "flowcontrol_panda_sim", "task": "two_block", "camera_names": [], "seed": 0}'
    tap = FlowControlTap(
        FlowControlTapConfig(inner=inner, key_source=key_source, environment_state=True, steer_horizon=8)
    )
    return tap


def test_a_steering_tap_refuses_to_record(clean_bus, tmp_path):
    """A recording runner (its --dataset.root) with the keys at the tap would store the wire layout:
    refused before anything connects."""
    from lerobot_flowcontrol.core.errors import InvalidInputError

    tap = _steering_tap(tmp_path)
    tap.recorder.root = str(tmp_path / "ds")  # what lerobot-rollout --dataset.root=... gives it
    with pytest.raises(InvalidInputError, match="cannot record a dataset"):
        tap.connect()
    assert not tap.is_connected


def test_the_tap_executes_only_actions_sampled_for_the_keys_it_holds(clean_bus, tmp_path):
    """A press changes the key epoch in the observation it is read with; an action of the epoch
    before (sampled for the released keys) is held through, one of the new epoch moves the arm."""
    from lerobot_flowcontrol.teleop import remote_steering

    tap = _steering_tap(tmp_path)
    tap.connect()
    try:
        names = list(tap.observation_features)
        assert names[:8] == PANDA.state_names and names[8] == "environment_state.0"
        assert list(tap.action_features)[-1] == remote_steering.EPOCH
        obs = tap.get_observation()  # the left key is held from t=0
        assert obs[remote_steering.ACTIVE] == 1.0 and obs[remote_steering.EPOCH] == 1.0
        assert obs["steer.dim.joint1.vel"] == 1.0 and obs["steer.dim.gripper.pos"] == 0.0
        assert obs["steer.u0.joint1.vel"] != 0.0  # the IK joint velocity, robot units
        steps = tap.inner._steps_in_trial
        move = {**dict.fromkeys(tap.inner.action_features, 0.5)}
        tap.send_action({**move, remote_steering.EPOCH: 0.0})  # sampled before the press
        assert tap.inner._steps_in_trial == steps and tap.skipped == 1 and tap.latency == []
        tap.send_action({**move, remote_steering.EPOCH: 1.0})
        assert tap.inner._steps_in_trial == steps + 1 and len(tap.latency) == 1
    finally:
        tap.disconnect()


def test_the_remote_server_and_the_tap_agree_on_the_wire_and_the_server_steers(clean_bus, tmp_path):
    """The contract the server derives from the checkpoint is the tap's observation and action, name
    for name; a chunk sampled with the steering components active follows the key, and every
    action carries the observation's key epoch."""
    import draccus
    from lerobot.inference import ObservationSnapshot
    from lerobot.remote_inference import ServerConfig

    from lerobot_flowcontrol.remote_inference.config import server_config
    from lerobot_flowcontrol.remote_inference.server import load_steering_deployment
    from lerobot_flowcontrol.teleop import remote_steering

    raw = server_config(checkpoint_path("pi05_two_block"), deployment="t", listen="tcp/127.0.0.1:1")
    raw["execution"]["warmup_calls"] = 1
    cfg = draccus.decode(ServerConfig, raw)  # as lerobot-policy-server reads its --config_path
    runner, _ = load_steering_deployment(cfg)
    state = next(f for f in runner.capabilities.features if f.name == "observation.state")

    tap = _steering_tap(tmp_path)
    tap.connect()
    try:
        assert list(state.names) == [k for k, v in tap.observation_features.items() if v is float]
        assert runner.capabilities.action_feature.names == tuple(tap.action_features)
        obs = tap.get_observation()
    finally:
        tap.disconnect()
    wire = np.array([obs[n] for n in state.names], dtype=np.float32)
    images = {
        f.name: np.zeros(f.shape, dtype=np.uint8) for f in runner.capabilities.features if f.kind == "rgb"
    }

    def chunk(values):
        torch.manual_seed(0)
        snap = ObservationSnapshot({**images, "observation.state": values}, 0.0, "put the block in the hole")
        return runner.predict(snap).canonical_actions

    unsteered = wire.copy()
    unsteered[state.names.index(remote_steering.ACTIVE)] = 0.0
    steered, free = chunk(wire), chunk(unsteered)
    assert steered.shape == (8, 9) and torch.all(steered[:, -1] == 1.0)
    target = obs["steer.u0.joint1.vel"]
    assert abs(steered[0, 0] - target) < abs(free[0, 0] - target)
    assert runner.policy.steering_state.held is None  # the input held for that one chunk only
    # The escalation level rides with the keys: the server samples at the K it gives.
    assert obs[remote_steering.LEVEL] == 0.0 and runner.policy.steering_state.last_perturb_steps == 0
    escalated = wire.copy()
    escalated[state.names.index(remote_steering.LEVEL)] = 1.0
    chunk(escalated)
    steering = runner.policy.config.steering
    k = steering.escalation.perturb_steps_at(1.0, steering.perturb_steps)
    assert k > 0 and runner.policy.steering_state.last_perturb_steps == k


def test_the_policys_key_source_reads_the_keys_once_per_robot_observation(clean_bus):
    """Under RTC the policy samples several chunks a tick, or one every few ticks; the scripted
    clock follows the robot's ticks either way."""
    src = _left_source()
    joints = dict.fromkeys(PANDA.state_names, 0.0)
    BUS.publish(joints, embodiment="panda", tick=1)
    for _ in range(3):  # several chunks in one tick
        src(None)
    assert src.keys._t == pytest.approx(1 / PANDA.control_hz)
    BUS.publish(joints, embodiment="panda", tick=2)
    src(None)
    assert src.keys._t == pytest.approx(2 / PANDA.control_hz)
    BUS.publish(joints, embodiment="panda", tick=5)  # one chunk every few ticks: the clock keeps up
    src(None)
    assert src.keys._t == pytest.approx(5 / PANDA.control_hz)


def test_the_steering_log_shows_in_lerobots_live_display(tmp_path):
    """--display_data=true: each logged tick's steer.* values go to LeRobot's rerun display under the
    dataset's feature names (read back from a saved recording)."""
    import rerun as rr

    from lerobot_flowcontrol.data.steer_log import SteerRecorder
    from lerobot_flowcontrol.teleop.keymaps import KeyState
    from lerobot_flowcontrol.teleop.runner_args import display_mode

    assert display_mode(["lerobot-record", "--display_data=true"]) == "rerun"
    assert display_mode(["lerobot-record", "--display_data=true", "--display_mode=foxglove"]) == "foxglove"
    assert display_mode(["lerobot-record"]) is None
    rr.init("steer-display-test")
    rrd = tmp_path / "live.rrd"
    rr.save(str(rrd))
    from lerobot.utils.rerun_visualization import log_rerun_data

    log_rerun_data(observation={"joint1.pos": 0.1}, action={"joint1.vel": 0.2})  # LeRobot's blueprint
    rec = SteerRecorder(PANDA.action_dim, root=str(tmp_path / "ds"))
    rec.display = "rerun"
    inp = KeyboardSteering(PANDA).user_action(np.asarray(PANDA.home), 0.0, KeyState(frozenset({"left"})), 8)
    obs = dict.fromkeys(PANDA.state_names, 0.0)
    for i in range(3):
        rr.set_time("frame_index", sequence=i)
        rec.tick(obs, {"is_success": False}, KeyState(frozenset({"left"})), inp)
    rr.disconnect()
    entities = {c.entity_path for c in rr.chunk.RrdReader(str(rrd)).store().schema().component_columns()}
    assert {"/steer.active", "/steer.keys", "/steer.cartesian", "/steer.user_action"} <= entities
    # ... and LeRobot's display lays them out in a view of their own.
    names = [v.name for v in log_rerun_data.blueprint.root_container.contents]
    assert names == ["observation", "action", "steering"]
    # LeRobot 0.7 re-sends its own layout when an entity appears (a camera, a prediction): the
    # steering view comes back with the next logged tick.
    log_rerun_data(observation={"joint1.pos": 0.1, "scene": np.zeros((8, 8, 3), np.uint8)})
    assert "steering" not in [v.name for v in log_rerun_data.blueprint.root_container.contents]
    rec.tick(obs, {"is_success": False}, KeyState(frozenset({"left"})), inp)
    names = [v.name for v in log_rerun_data.blueprint.root_container.contents]
    assert names[-1] == "steering" and "observation" in names
    rec.finish()  # nothing recorded there: a warning, nothing attached
