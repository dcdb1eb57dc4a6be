"""The small flow-matching policy ``smallflow_fc``: trains, acts, and steers through the shared path."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_flowcontrol.core import SteeringConfig
from lerobot_flowcontrol.core.normalization import ActionNormalizer
from lerobot_flowcontrol.policies.smallflow_fc.configuration_smallflow_fc import SmallFlowFCConfig
from lerobot_flowcontrol.policies.smallflow_fc.modeling_smallflow_fc import SmallFlowFCPolicy, SmallFlowPolicy

BIN = Path(sys.executable).parent

SHIPPED_SEEDS = range(500000, 500008)

SHIPPED_AUTONOMOUS_SUCCESS = (
    8  # measured on the shipped weights (seeds 500000-500007); re-measure when retrained
)
# The shipped marker_bowl on Table 1's first seeds (100000-100007) at one thread: (successes,
# first reached the red marker); re-measure when retrained.
MARKER_BOWL_SEEDS = range(100000, 100008)
MARKER_BOWL_AUTONOMOUS = (5, 5)
# The shipped five_block at 4 cm on Fig. 5's first seeds (100000-100007), steered by the `average`
# operator at one thread with the shipped steering (escalation on): the intended block placed;
# re-measure when retrained or when the steering defaults change.
FIVE_BLOCK_SEEDS = range(100000, 100008)
FIVE_BLOCK_AVERAGE_PLACED = 6


def _policy(seed=0, env_dim=16, **kw):
    torch.manual_seed(seed)
    cfg = SmallFlowFCConfig(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (8,)),
            "observation.environment_state": PolicyFeature(FeatureType.ENV, (env_dim,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (8,))},
        device="cpu",
        width=64,
        depth=2,
        **kw,
    )
    return SmallFlowFCPolicy(cfg)


def _identity_preprocessor(policy):
    """The policy's own preprocessor with stats that leave its inputs as they are (mean 0, std 1;
    actions' quantiles at -1 / +1), so a test reads what the preprocessor steps themselves added."""
    return _preprocessor(policy, mean=0.0, std=1.0)


def _preprocessor(policy, mean: float, std: float):
    """The policy's own preprocessor with every input's stats at ``mean`` / ``std``."""
    from lerobot.policies.factory import make_pre_post_processors

    stats = {
        k: {"mean": torch.full(f.shape, mean), "std": torch.full(f.shape, std)}
        for k, f in policy.config.input_features.items()
    }
    stats["action"] = {q: torch.full((8,), v) for q, v in (("q01", -1.0), ("q99", 1.0))}
    return make_pre_post_processors(policy.config, dataset_stats=stats)[0]


def _batch(b=4, hist=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    shape = (b, hist) if hist else (b,)
    return {
        "observation.state": torch.randn(*shape, 8, generator=g),
        "observation.environment_state": torch.randn(*shape, 16, generator=g),
    }


def _shipped(name: str = "two_block"):
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import load_policy

    torch.set_num_threads(1)
    return load_policy(str(checkpoint_path(name)))


def test_unsteered_matches_the_plain_policy_bit_for_bit():
    fc = _policy()
    plain = SmallFlowPolicy(fc.config)
    plain.load_state_dict(fc.state_dict())
    noise = torch.randn(4, 16, 8)
    assert torch.equal(
        fc.predict_action_chunk(_batch(), noise=noise.clone()),
        plain.predict_action_chunk(_batch(), noise=noise.clone()),
    )


def test_steering_uses_the_shared_ic_path():
    fc = _policy()
    with torch.no_grad():
        fc.model.out.weight.zero_()
        fc.model.out.bias.zero_()  # zero velocity: the chunk is the initial condition
    fc.config.steering = SteeringConfig(tau=8, dims=[0, 1])
    fc.set_action_normalizer(ActionNormalizer(mode="IDENTITY", stats={}))
    u = torch.full((8,), 0.7)
    noise = torch.randn(4, 16, 8)
    out = fc.predict_action_chunk(_batch(), noise=noise.clone(), steer_action=u)
    assert torch.allclose(out[:, :8, :2], torch.full((4, 8, 2), 0.7))
    assert torch.equal(out[:, 8:], noise[:, 8:]) and torch.equal(out[:, :, 2:], noise[:, :, 2:])
    assert torch.allclose(fc.last_steering_diagnostics.alignment, torch.ones(4))


def test_training_reduces_the_flow_matching_loss():
    fc = _policy()
    b = {
        **_batch(32, hist=3),
        "action": torch.randn(32, 16, 8) * 0.1 + 0.5,
        "action_is_pad": torch.zeros(32, 16, dtype=torch.bool),
    }
    opt = torch.optim.AdamW(fc.parameters(), lr=3e-3)
    first = None
    for _ in range(60):
        loss, _ = fc.forward(b)
        first = first if first is not None else loss.item()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.5 * first


def test_select_action_keeps_an_observation_history():
    fc = _policy(obs_history=[-2, 0])
    fc.reset()
    for t in range(3):
        a = fc.select_action(_batch(1, seed=t))
        assert a.shape == (1, 8)
    assert len(fc._history) == 3
    with pytest.raises(ValueError, match="obs_history"):
        _policy(obs_history=[-3, -1])


def test_obs_clip_bounds_outlying_inputs_in_training_and_acting():
    """obs_clip: an input far outside the data (a held block's tilt at 35 std) acts like one at
    the clip, in sampling and in the training loss; inputs inside the clip are untouched."""
    clipped, plain = _policy(obs_clip=5.0), _policy()
    with torch.no_grad():  # adaLN gates start at zero (every block the identity, blind to obs): open them
        for blk in clipped.model.blocks:
            blk.ada.weight.normal_(std=0.1)
            blk.ada.bias.normal_(std=0.1)
    plain.load_state_dict(clipped.state_dict())
    noise = torch.randn(4, 16, 8)
    far, edge, inside = _batch(), _batch(), _batch()
    far["observation.environment_state"][:, 4] = 35.0
    edge["observation.environment_state"][:, 4] = 5.0
    inside["observation.environment_state"] = inside["observation.environment_state"].clamp(-4.0, 4.0)
    inside["observation.state"] = inside["observation.state"].clamp(-4.0, 4.0)

    def chunk(p, b):
        return p.predict_action_chunk(b, noise=noise.clone())

    assert torch.equal(chunk(clipped, far), chunk(clipped, edge))
    assert not torch.allclose(chunk(plain, far), chunk(plain, edge))
    assert torch.equal(chunk(clipped, inside), chunk(plain, inside))
    act = {"action": torch.randn(4, 16, 8), "action_is_pad": torch.zeros(4, 16, dtype=torch.bool)}
    torch.manual_seed(1)
    loss_far, _ = clipped.forward({**far, **act})
    torch.manual_seed(1)
    loss_edge, _ = clipped.forward({**edge, **act})
    assert torch.equal(loss_far, loss_edge)
    with pytest.raises(ValueError, match="obs_clip"):
        _policy(obs_clip=0.0)


def test_tcp_features_are_the_sims_tcp_and_reach_the_model(tmp_path):
    """tcp_features: the preprocessor adds the TCP position by forward kinematics of the raw joints
    (the MuJoCo site's position, for single frames and history stacks), the policy conditions on it,
    and a saved checkpoint reloads with the step (registered by name)."""
    from lerobot.processor import PolicyProcessorPipeline

    from lerobot_flowcontrol.policies.smallflow_fc.configuration_smallflow_fc import OBS_TCP
    from lerobot_flowcontrol.policies.smallflow_fc.processor_smallflow_fc import TCP_SCALE
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    fc = _policy(tcp_features=True)
    pre = _identity_preprocessor(fc)
    env = FlowControlPandaEnv("two_block", obs_images=False)
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        obs, *_ = env.step(np.r_[np.full(7, 0.3), 0.0].astype(np.float32))
    state = torch.from_numpy(obs["agent_pos"])[None]
    want = (torch.from_numpy(env.tcp_pos).float() - torch.tensor(env.embodiment.workspace_center)) / TCP_SCALE
    one = pre({"observation.state": state, "observation.environment_state": torch.zeros(1, 16)})
    # 1 mm: MuJoCo's site position after mj_step lags the joints by one 2 ms physics substep.
    assert torch.allclose(one[OBS_TCP][0], want, atol=0.01)
    hist = pre(
        {
            "observation.state": state[:, None].expand(2, 3, 8),
            "observation.environment_state": torch.zeros(2, 3, 16),
        }
    )
    assert hist[OBS_TCP].shape == (2, 3, 3) and torch.equal(hist[OBS_TCP][1, 2], one[OBS_TCP][0])
    # The model sees it: another TCP, another chunk (same noise). adaLN gates start at zero (every
    # block the identity), so open them first.
    with torch.no_grad():
        for blk in fc.model.blocks:
            blk.ada.weight.normal_(std=0.1)
            blk.ada.bias.normal_(std=0.1)
    noise = torch.randn(1, 16, 8)
    b = {k: v for k, v in one.items() if k.startswith("observation.")}
    moved = {**b, OBS_TCP: b[OBS_TCP] + 1.0}
    assert not torch.allclose(
        fc.predict_action_chunk(b, noise=noise.clone()), fc.predict_action_chunk(moved, noise=noise.clone())
    )
    with pytest.raises(KeyError, match="tcp_features"):
        fc.predict_action_chunk({k: v for k, v in b.items() if k != OBS_TCP})
    pre.save_pretrained(tmp_path)
    again = PolicyProcessorPipeline.from_pretrained(tmp_path, config_filename="policy_preprocessor.json")
    assert torch.allclose(
        again({"observation.state": state, "observation.environment_state": torch.zeros(1, 16)})[OBS_TCP],
        one[OBS_TCP],
    )


def test_average_checkpoints_is_the_mean_of_the_weights_and_loads(tmp_path):
    from lerobot_flowcontrol.checkpoints.averaging import average_checkpoints, run_checkpoints

    dirs = []
    for i in range(3):
        d = tmp_path / "run" / "checkpoints" / f"{(i + 1) * 100:06d}" / "pretrained_model"
        _policy(seed=i).save_pretrained(d)
        dirs.append(d)
    assert run_checkpoints(tmp_path / "run", from_step=200) == dirs[1:]
    out = average_checkpoints(dirs, tmp_path / "avg")
    avg = SmallFlowFCPolicy.from_pretrained(out)
    parts = [SmallFlowFCPolicy.from_pretrained(d).state_dict() for d in dirs]
    for k, v in avg.state_dict().items():
        torch.testing.assert_close(v, sum(p[k] for p in parts) / 3)
    assert not torch.equal(avg.state_dict()["model.out.weight"], parts[-1]["model.out.weight"])
    with pytest.raises(FileExistsError, match="--overwrite"):
        average_checkpoints(dirs, out)
    with pytest.raises(ValueError, match="at least 2"):
        average_checkpoints(dirs[:1], tmp_path / "one")
    other = tmp_path / "other"
    _policy(seed=0, heads=2).save_pretrained(other)
    with pytest.raises(ValueError, match="one training run"):
        average_checkpoints([dirs[0], other], tmp_path / "mixed")
    with pytest.raises(FileNotFoundError, match="saved steps: 100, 200, 300"):
        run_checkpoints(tmp_path / "run", from_step=400)
    # `--resume=true` writes its checkpoints with `pretrained_path` set: still the same run
    resumed = tmp_path / "run" / "checkpoints" / "000400" / "pretrained_model"
    p = _policy(seed=3)
    p.config.pretrained_path = str(dirs[-1])
    p.save_pretrained(resumed)
    both = SmallFlowFCPolicy.from_pretrained(average_checkpoints([dirs[-1], resumed], tmp_path / "r"))
    torch.testing.assert_close(
        both.state_dict()["model.out.weight"],
        (parts[-1]["model.out.weight"] + p.state_dict()["model.out.weight"]) / 2,
    )


def test_action_history_conditions_the_chunk_and_is_recorded():
    fc = _policy(seed=1, action_history=8)
    with torch.no_grad():
        # adaLN gates start at zero (blocks are identity): open them so conditioning reaches the output
        for blk in fc.model.blocks:
            blk.ada.bias.normal_(0, 0.5)
    fc.reset()
    b = _batch(1)
    torch.manual_seed(0)
    first = fc.select_action(b)
    assert len(fc._executed) == 1 and torch.equal(fc._executed[-1], first)
    for _ in range(fc.config.n_action_steps - 1):
        fc.select_action(b)
    hist = fc._with_executed(fc._with_history(b))
    assert hist["action_history_is_pad"].sum().item() == 0  # 8 executed actions fill the history
    noise = torch.randn(1, 16, 8)
    with_past = fc.predict_action_chunk(hist, noise=noise)
    without = fc.predict_action_chunk(b, noise=noise)
    assert not torch.allclose(with_past, without, atol=1e-4)


def test_training_splits_past_and_future_actions():
    fc = _policy(action_history=8)
    with torch.no_grad():
        for blk in fc.model.blocks:
            blk.ada.bias.normal_(0, 0.5)  # zero-initialised gates would hide the condition
    h, c = fc.config.action_history, fc.config.chunk_size
    assert fc.config.action_delta_indices == list(range(-h, c))
    acts = torch.randn(4, h + c, 8)
    pad = torch.zeros(4, h + c, dtype=torch.bool)
    torch.manual_seed(0)
    loss_a, _ = fc.forward({**_batch(4, hist=3), "action": acts, "action_is_pad": pad})
    acts2 = acts.clone()
    acts2[:, :h] += 1.0  # only the past changes: a different condition, same targets
    torch.manual_seed(0)
    loss_b, _ = fc.forward({**_batch(4, hist=3), "action": acts2, "action_is_pad": pad})
    assert loss_a.item() != loss_b.item()
    pad[:, h:] = True  # every target padded: nothing to learn
    loss_c, _ = fc.forward({**_batch(4, hist=3), "action": acts, "action_is_pad": pad})
    assert loss_c.item() == 0.0


def test_in_memory_frames_give_lerobots_items(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_flowcontrol.data.demos import DemoConfig, make_demos
    from lerobot_flowcontrol.data.frame_reader import preload

    make_demos(
        DemoConfig(task="two_block", episodes=2, out=str(tmp_path / "d"), images="none", push_prob=1.0),
        progress=False,
    )
    fps = 15
    dt = {"observation.state": [i / fps for i in (-6, -3, 0)], "action": [i / fps for i in range(-8, 16)]}
    ref = LeRobotDataset("local/t", root=tmp_path / "d", delta_timestamps=dt)
    fast = LeRobotDataset("local/t", root=tmp_path / "d", delta_timestamps=dt)
    assert preload(fast)
    n = len(ref)
    _assert_same_items(ref, fast, (0, 1, 7, n // 2, n - 3, n - 1))


def _assert_same_items(ref, fast, rows) -> None:
    # One item at a time, and as a batch: a DataLoader asks LeRobot 0.7's reader for whole batches
    # (``__getitems__``), which gathers each delta window through one-column views.
    pairs = [(ref[i], fast[i]) for i in rows]
    pairs += list(zip(ref.__getitems__(list(rows)), fast.__getitems__(list(rows)), strict=True))
    for i, (a, b) in zip([*rows, *rows], pairs, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            if torch.is_tensor(a[k]):
                assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), (i, k)
            else:
                assert a[k] == b[k], (i, k)


def test_in_memory_frames_with_images_give_lerobots_items(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_flowcontrol.data.frame_reader import preload
    from lerobot_flowcontrol.policies.tiny import make_tiny_dataset

    make_tiny_dataset(tmp_path / "d", episodes=2, frames=10)
    dt = {"action": [i / 15 for i in range(8)]}
    ref = LeRobotDataset("local/tiny_fc", root=tmp_path / "d", delta_timestamps=dt)
    fast = LeRobotDataset("local/tiny_fc", root=tmp_path / "d", delta_timestamps=dt)
    assert ref.meta.camera_keys and preload(fast)
    _assert_same_items(ref, fast, (0, 3, 9, 10, 19))


@pytest.mark.slow  # closed-loop episodes: in `make test`, not the unit loop
def test_shipped_checkpoint_seeded_success_count():
    from lerobot_flowcontrol.experiments.rollouts import run_episode
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    policy, pre, post = _shipped()
    env = FlowControlPandaEnv("two_block", obs_images=False)
    res = [run_episode(policy, pre, post, env, s) for s in SHIPPED_SEEDS]
    assert sum(r.success for r in res) == SHIPPED_AUTONOMOUS_SUCCESS, [
        (r.seed, r.success, r.reached) for r in res
    ]


@pytest.mark.slow  # closed-loop episodes: in `make test`, not the unit loop
def test_shipped_marker_bowl_seeded_success_count():
    from lerobot_flowcontrol.experiments.rollouts import run_episode
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    policy, pre, post = _shipped("marker_bowl")
    env = FlowControlPandaEnv("marker_bowl", obs_images=False)
    res = [run_episode(policy, pre, post, env, s) for s in MARKER_BOWL_SEEDS]
    counts = (sum(r.success for r in res), sum(r.reached == "marker_red" for r in res))
    assert counts == MARKER_BOWL_AUTONOMOUS, [(r.seed, r.success, r.reached, r.picked) for r in res]


@pytest.mark.slow  # closed-loop episodes: in `make test`, not the unit loop
def test_shipped_five_block_seeded_placed_count():
    from lerobot_flowcontrol.experiments import five_block as fb

    policy, pre, post = _shipped("five_block")
    cond = fb.FiveBlockCondition("operator average", "average")
    row = fb.run_condition(policy, pre, post, 4, cond, FIVE_BLOCK_SEEDS, progress=False)
    assert row["placed_correct"] == FIVE_BLOCK_AVERAGE_PLACED, {k: v for k, v in row.items() if "_" in k}


@pytest.mark.slow  # closed-loop episodes: in `make test`, not the unit loop
def test_a_short_left_press_reaches_left_more_often_than_no_press():
    from lerobot_flowcontrol.experiments.rollouts import press_left_until_near_left_block, run_episode
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    policy, pre, post = _shipped()
    policy.config.steering.tau = 16
    env = FlowControlPandaEnv("two_block", obs_images=False)
    seeds = range(500100, 500106)
    none = [run_episode(policy, pre, post, env, s) for s in seeds]
    left = [
        run_episode(policy, pre, post, env, s, operator=press_left_until_near_left_block()) for s in seeds
    ]
    n_none = sum(r.reached == "block_left" for r in none)
    n_left = sum(r.reached == "block_left" for r in left)
    assert n_left > n_none and n_left >= 5, (n_none, n_left)
    assert all(r.steered_steps > 0 for r in left) and not any(r.steered_steps for r in none)


def test_baseline_modes_through_the_policy():
    fc = _policy(seed=2)
    b = _batch(2, hist=3)
    noise = torch.randn(2, 16, 8)
    u = torch.full((8,), 0.7)
    plain = fc.predict_action_chunk(b, noise=noise.clone())
    fc.config.steering = SteeringConfig(mode="override", tau=4, dims=[0, 2])
    out = fc.predict_action_chunk(b, noise=noise.clone(), steer_action=u, steer_normalized=True)
    torch.testing.assert_close(out[:, :4, [0, 2]], torch.full((2, 4, 2), 0.7))
    torch.testing.assert_close(out[:, 4:], plain[:, 4:])
    fc.config.steering = SteeringConfig(mode="partial", tau=4, dims=[0, 2], gamma=0.0)
    torch.testing.assert_close(
        fc.predict_action_chunk(b, noise=noise.clone(), steer_action=u, steer_normalized=True), out
    )
    fc.config.steering = SteeringConfig(mode="partial", tau=4, dims=[0, 2], gamma=1.0)
    torch.testing.assert_close(
        fc.predict_action_chunk(b, noise=noise.clone(), steer_action=u, steer_normalized=True), plain
    )
    fc.config.steering = SteeringConfig(mode="inversion", tau=4, dims=[0, 2])
    inv = fc.predict_action_chunk(b, noise=noise.clone(), steer_action=u, steer_normalized=True)
    assert inv.shape == plain.shape and torch.isfinite(inv).all()
    assert fc.last_steering_diagnostics is not None


def test_sample_distance_probe_leaves_the_episode_unchanged():
    """The conformity probe draws extra samples; with the RNG and steering state restored the
    episode is the same one, action for action."""
    from lerobot_flowcontrol.experiments.rollouts import press_left_until_near_left_block, run_episode
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    policy, pre, post = _shipped()
    policy.config.steering.tau = 16
    env = FlowControlPandaEnv("two_block", obs_images=False)
    plain = run_episode(policy, pre, post, env, 500200, operator=press_left_until_near_left_block())
    q_plain = env.q.copy()
    probed = run_episode(
        policy, pre, post, env, 500200, operator=press_left_until_near_left_block(), sample_distance=3
    )
    assert (plain.seconds, plain.reached, plain.success, plain.alignment) == (
        probed.seconds,
        probed.reached,
        probed.success,
        probed.alignment,
    )
    assert np.array_equal(q_plain, env.q)
    chunks = probed.sample_distance
    assert (
        len(chunks) >= round(probed.seconds * 15 / 8)
        and any(s for s, _, _ in chunks)
        and not all(s for s, _, _ in chunks)
    )
    assert all(d >= 0 for _, d, _ in chunks)


def test_velocity_hook_nests_and_restores_the_parents_method_on_exceptions():
    fc = _policy()
    module = fc.flow_module
    calls = []

    def outer(denoise_step, args, kwargs):
        calls.append("outer")
        return denoise_step(*args, **kwargs)

    def zero(denoise_step, args, kwargs):
        calls.append("zero")
        return 0 * denoise_step(*args, **kwargs)

    noise = torch.randn(2, fc.config.chunk_size, fc.config.max_action_dim)
    with fc.velocity_hook(outer):
        outer_hook = module.__dict__["denoise_step"]
        with fc.velocity_hook(zero):
            out = fc.predict_action_chunk(_batch(2), noise=noise.clone())
        # The inner hook wrapped the outer one (zero velocity: the chunk is the noise), then left it in place.
        assert torch.equal(out, noise)
        n = fc.config.num_inference_steps
        assert calls == ["zero", "outer"] * n
        assert module.__dict__["denoise_step"] is outer_hook
        with pytest.raises(RuntimeError, match="boom"), fc.velocity_hook(zero):
            raise RuntimeError("boom")
        assert module.__dict__["denoise_step"] is outer_hook
    assert "denoise_step" not in module.__dict__
    # Without hooks the plain method runs again.
    assert not torch.equal(fc.predict_action_chunk(_batch(2), noise=noise.clone()), noise)


def test_observers_and_unsteered_samples_leave_the_rng_and_the_state_alone():
    fc = _policy()
    fc.set_action_normalizer(ActionNormalizer("IDENTITY", {}))
    b = _batch(2)
    seen = []
    torch.manual_seed(3)
    ref = fc.predict_action_chunk(b, steer_action=torch.ones(8))
    torch.manual_seed(3)
    with fc.observe_chunks(
        lambda batch, actions, steered: seen.append((steered, fc.sample_unsteered(batch)))
    ):
        got = fc.predict_action_chunk(b, steer_action=torch.ones(8))
        fc.predict_action_chunk(b)
    assert torch.equal(got, ref)  # the observer's extra samples did not move the RNG stream
    assert [s for s, _ in seen] == [True, False]
    assert fc.last_steering_diagnostics is None  # the last chunk was unsteered
    fc.predict_action_chunk(b)
    assert len(seen) == 2  # the observer is gone after the block


def test_object_poses_come_from_the_simulated_robot_when_a_runner_does_not_pass_them():
    """lerobot-rollout passes the robot's scalars and images only: the preprocessor's step takes the
    object poses the simulated robot published; with none published it is a clear error."""
    from lerobot_flowcontrol.core.errors import MissingInputError
    from lerobot_flowcontrol.policies.observation_sources import EnvironmentStateProcessorStep
    from lerobot_flowcontrol.robots.config_flowcontrol_panda_sim import FlowControlPandaSimConfig
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim
    from lerobot_flowcontrol.teleop.bus import BUS

    step = EnvironmentStateProcessorStep()
    BUS.clear()
    with pytest.raises(MissingInputError, match="flowcontrol_panda_sim or flowcontrol_so101_sim"):
        step.observation({"observation.state": torch.zeros(1, 8)})
    given = {"observation.state": torch.zeros(1, 8), "observation.environment_state": torch.ones(1, 16)}
    assert step.observation(given) is given  # a runner that passes it wins
    robot = FlowControlPandaSim(FlowControlPandaSimConfig(image_size=32, camera_names=[]))
    robot.connect()
    try:
        robot.get_observation()
        out = step.observation({"observation.state": torch.zeros(1, 8)})
        want = torch.from_numpy(robot.env._obs()["environment_state"])[None]
        torch.testing.assert_close(out["observation.environment_state"], want)
    finally:
        robot.disconnect()
        BUS.clear()


def test_relative_positions_are_object_minus_sim_tcp(tmp_path):
    """relative_positions: the preprocessor adds each listed position of the env state minus the
    TCP (the sim's own site, in the TCP feature's scale), for single frames and history stacks; the
    model widens its input by them and a saved checkpoint's processor reloads them; a layout that
    does not fit the env state, or no tcp_features, is refused with what to do."""
    from lerobot.processor import PolicyProcessorPipeline

    from lerobot_flowcontrol.policies.smallflow_fc.configuration_smallflow_fc import OBS_RELATIVE
    from lerobot_flowcontrol.policies.smallflow_fc.processor_smallflow_fc import TCP_SCALE
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    env = FlowControlPandaEnv("two_block", obs_images=False)
    slices = env.layout.position_slices()
    assert slices == [[0, 3], [7, 3], [14, 2]]  # two blocks' xyz, the hole's xy: 16 dims
    plain = _policy(tcp_features=True)
    fc = _policy(tcp_features=True, relative_positions=slices)
    n_plain = sum(p.numel() for p in plain.model.parameters())
    assert sum(p.numel() for p in fc.model.parameters()) > n_plain  # 8 more inputs per frame
    pre = _identity_preprocessor(fc)
    obs, _ = env.reset(seed=4)
    for _ in range(4):
        obs, *_ = env.step(np.r_[np.full(7, -0.2), 0.0].astype(np.float32))
    state = torch.from_numpy(obs["agent_pos"])[None]
    es = torch.from_numpy(obs["environment_state"])[None]
    tcp = torch.from_numpy(env.tcp_pos).float()
    left, _ = env.object_pose("block_left")
    hole = env.fixtures["hole"]
    one = pre({"observation.state": state, "observation.environment_state": es})
    rel = one[OBS_RELATIVE][0]
    assert rel.shape == (8,)
    assert torch.allclose(rel[:3], (torch.from_numpy(left).float() - tcp) / TCP_SCALE, atol=0.01)
    assert torch.allclose(rel[6:], (torch.tensor(hole[:2]).float() - tcp[:2]) / TCP_SCALE, atol=0.01)
    hist = pre(
        {
            "observation.state": state[:, None].expand(2, 3, 8),
            "observation.environment_state": es[:, None].expand(2, 3, 16),
        }
    )
    assert hist[OBS_RELATIVE].shape == (2, 3, 8) and torch.equal(hist[OBS_RELATIVE][1, 0], rel)
    b = {k: v for k, v in one.items() if k.startswith("observation.")}
    with pytest.raises(KeyError, match="relative_positions"):
        fc.predict_action_chunk({k: v for k, v in b.items() if k != OBS_RELATIVE})
    assert fc.predict_action_chunk(b).shape == (1, 16, 8)
    pre.save_pretrained(tmp_path)
    again = PolicyProcessorPipeline.from_pretrained(tmp_path, config_filename="policy_preprocessor.json")
    assert torch.equal(
        again({"observation.state": state, "observation.environment_state": es})[OBS_RELATIVE],
        one[OBS_RELATIVE],
    )
    with pytest.raises(ValueError, match="tcp_features"):
        _policy(relative_positions=slices)
    with pytest.raises(ValueError, match="length 2"):
        _policy(tcp_features=True, relative_positions=[[0, 4]])
    with pytest.raises(ValueError, match="16 dims"):
        _policy(tcp_features=True, relative_positions=[[14, 3]])


def test_object_offsets_are_one_object_minus_another(tmp_path):
    """object_offsets: the preprocessor adds the held cup's position minus the base's (env state
    triples), at OFFSET_SCALE and clipped, for single frames and history stacks, with no TCP
    features; the model widens by them and needs them, a saved processor reloads them, and a triple
    that is malformed or outside the env state is refused with what to do."""
    from lerobot.processor import PolicyProcessorPipeline

    from lerobot_flowcontrol.policies.smallflow_fc.configuration_smallflow_fc import OBS_OFFSETS
    from lerobot_flowcontrol.policies.smallflow_fc.processor_smallflow_fc import OFFSET_CLIP, OFFSET_SCALE
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    env = FlowControlPandaEnv("cup_stack", obs_images=False)
    assert env.layout.position_slices() == [[0, 3], [7, 3], [14, 3]]  # three cups' xyz: 21 dims
    offsets = [[7, 0, 2], [14, 0, 2]]  # cup_1 and cup_2, each minus the base cup_0 (xy)

    def policy(**kw):
        return _policy(env_dim=21, **kw)

    fc, plain = policy(object_offsets=offsets), policy()
    assert sum(p.numel() for p in fc.model.parameters()) > sum(p.numel() for p in plain.model.parameters())
    pre = _identity_preprocessor(fc)
    obs, _ = env.reset(seed=3)
    es = torch.from_numpy(obs["environment_state"])[None].clone()
    state = torch.from_numpy(obs["agent_pos"])[None]
    cup = {i: torch.from_numpy(env.object_pose(f"cup_{i}")[0]).float() for i in range(3)}
    # Cup 1 a centimetre off cup 0 (inside the clip); cup 2 where the scene put it (on this seed
    # over 10 cm away along an axis: the assert below checks that the clip acts).
    es[0, 7:9] = cup[0][:2] + torch.tensor([0.01, -0.004])
    one = pre({"observation.state": state, "observation.environment_state": es})[OBS_OFFSETS][0]
    assert one.shape == (4,)
    torch.testing.assert_close(one[:2], torch.tensor([0.01, -0.004]) / OFFSET_SCALE, atol=1e-4, rtol=0)
    far = (cup[2][:2] - cup[0][:2]) / OFFSET_SCALE
    assert far.abs().max() > OFFSET_CLIP  # the scene's cups are far apart: the clip acts
    torch.testing.assert_close(one[2:], far.clamp(-OFFSET_CLIP, OFFSET_CLIP))
    hist = pre(
        {
            "observation.state": state[:, None].expand(2, 3, 8),
            "observation.environment_state": es[:, None].expand(2, 3, 21),
        }
    )
    assert hist[OBS_OFFSETS].shape == (2, 3, 4) and torch.equal(hist[OBS_OFFSETS][1, 2], one)
    # Frame by frame, on raw metres: a stack whose frames differ, under stats that would move a
    # step run after the normaliser.
    frames = es[0].repeat(3, 1)
    frames[0, 7:10] = cup[0] + torch.tensor([0.02, 0.0, 0.03])
    scaled = _preprocessor(fc, mean=0.3, std=2.0)
    pre3 = _preprocessor(policy(object_offsets=[[7, 0, 3]]), mean=0.3, std=2.0)
    stack = pre3(
        {"observation.state": state[:, None].expand(1, 3, 8), "observation.environment_state": frames[None]}
    )
    torch.testing.assert_close(
        stack[OBS_OFFSETS][0, 0], torch.tensor([0.02, 0.0, 0.03]) / OFFSET_SCALE, atol=1e-4, rtol=0
    )
    torch.testing.assert_close(
        stack[OBS_OFFSETS][0, 1], torch.cat([one[:2], torch.zeros(1)]), atol=1e-4, rtol=0
    )
    assert torch.equal(
        scaled({"observation.state": state, "observation.environment_state": es})[OBS_OFFSETS][0], one
    )
    b = {
        k: v
        for k, v in pre({"observation.state": state, "observation.environment_state": es}).items()
        if k.startswith("observation.")
    }
    with pytest.raises(KeyError, match="object_offsets"):
        fc.predict_action_chunk({k: v for k, v in b.items() if k != OBS_OFFSETS})
    assert fc.predict_action_chunk(b).shape == (1, 16, 8)
    pre.save_pretrained(tmp_path)
    again = PolicyProcessorPipeline.from_pretrained(tmp_path, config_filename="policy_preprocessor.json")
    out = again({"observation.state": state, "observation.environment_state": es})[OBS_OFFSETS][0]
    assert torch.equal(out, one)
    for bad in ([[7, 0]], [[7, 7, 2]], [[7, 0, 4]], [[-1, 0, 2]], [[7, 5, 3]], [[7.5, 0, 2]], [7, 0, 2]):
        with pytest.raises(ValueError, match="start, from, length"):
            policy(object_offsets=bad)
    with pytest.raises(ValueError, match="21 dims"):
        policy(object_offsets=[[19, 0, 3]])


def test_nearest_first_sorts_the_objects_by_their_distance_to_the_tcp(tmp_path):
    """nearest_first: the preprocessor adds the first N relative positions again, nearest the TCP
    (xy) first, frame by frame; moving the arm over the other block swaps them; the model widens by
    them, a saved processor reloads them, and a count that does not name alike slices is refused."""
    from lerobot.processor import PolicyProcessorPipeline

    from lerobot_flowcontrol.policies.smallflow_fc.configuration_smallflow_fc import OBS_NEAREST, OBS_RELATIVE
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    env = FlowControlPandaEnv("two_block", obs_images=False)
    slices = env.layout.position_slices()  # two blocks' xyz, then the hole's xy
    fc = _policy(tcp_features=True, relative_positions=slices, nearest_first=2)
    plain = _policy(tcp_features=True, relative_positions=slices)
    assert sum(p.numel() for p in fc.model.parameters()) > sum(p.numel() for p in plain.model.parameters())
    pre = _identity_preprocessor(fc)
    obs, _ = env.reset(seed=4)
    es = torch.from_numpy(obs["environment_state"])[None].clone()
    state = torch.from_numpy(obs["agent_pos"])[None]

    def nearest(es):
        out = pre({"observation.state": state, "observation.environment_state": es})
        rel = out[OBS_RELATIVE][0]
        return out[OBS_NEAREST][0], rel[:3], rel[3:6]

    # Put each block in turn right under the TCP: it must come first, the other second.
    tcp = torch.from_numpy(env.tcp_pos).float()
    for under, other in ((0, 7), (7, 0)):
        moved = es.clone()
        moved[0, under : under + 2] = tcp[:2] + 0.01
        moved[0, other : other + 2] = tcp[:2] + 0.2
        near, rel_a, rel_b = nearest(moved)
        first, second = (rel_a, rel_b) if under == 0 else (rel_b, rel_a)
        assert near.shape == (6,)
        assert torch.equal(near[:3], first) and torch.equal(near[3:], second)
    # A history stack sorts each frame by its own distances: block A under the TCP in the first
    # frame, block B in the last.
    frames = []
    for a_off, b_off in ((0.01, 0.2), (0.01, 0.01), (0.2, 0.01)):  # A under; a tie; B under
        moved = es[0].clone()
        moved[0:2], moved[7:9] = tcp[:2] + a_off, tcp[:2] + b_off
        frames.append(moved)
    stack = torch.stack(frames)[None].expand(2, 3, 16)
    hist = pre({"observation.state": state[:, None].expand(2, 3, 8), "observation.environment_state": stack})
    assert hist[OBS_NEAREST].shape == (2, 3, 6)
    for f in (0, 2):
        assert torch.equal(hist[OBS_NEAREST][1, f], nearest(stack[:1, f])[0])
    first_a, first_b = hist[OBS_NEAREST][0, 0, :3], hist[OBS_NEAREST][0, 2, :3]
    assert torch.allclose(first_a, hist[OBS_RELATIVE][0, 0, :3]) and torch.allclose(
        first_b, hist[OBS_RELATIVE][0, 2, 3:6]
    )
    # A tie keeps the listed order.
    tie = hist[OBS_NEAREST][0, 1]
    assert torch.equal(tie, hist[OBS_RELATIVE][0, 1, :6])
    one = pre({"observation.state": state, "observation.environment_state": es})
    b = {k: v for k, v in one.items() if k.startswith("observation.")}
    with pytest.raises(KeyError, match="nearest_first"):
        fc.predict_action_chunk({k: v for k, v in b.items() if k != OBS_NEAREST})
    assert fc.predict_action_chunk(b).shape == (1, 16, 8)
    pre.save_pretrained(tmp_path)
    again = PolicyProcessorPipeline.from_pretrained(tmp_path, config_filename="policy_preprocessor.json")
    assert torch.equal(
        again({"observation.state": state, "observation.environment_state": es})[OBS_NEAREST][0],
        nearest(es)[0],
    )
    with pytest.raises(ValueError, match="one length"):
        _policy(tcp_features=True, relative_positions=slices, nearest_first=3)  # the hole is xy only
    with pytest.raises(ValueError, match="0 \\(off\\) or 2 to 3"):
        _policy(tcp_features=True, relative_positions=slices, nearest_first=4)
    with pytest.raises(ValueError, match="relative_positions too"):
        _policy(tcp_features=True, nearest_first=2)
