"""Flow control with LeRobot's Real-Time Chunking on the tiny real pi0.5 (RTC on, execution horizon
8, inference delay 2): RTC unchanged without input; with an input the intent survives RTC instead
of being pulled back to the previous chunk; and what the composition relies on in LeRobot's RTC."""

from __future__ import annotations

import inspect

import pytest
import torch
from lerobot.policies.common import flow_matching
from lerobot.policies.factory import make_pre_post_processors
from lerobot.policies.pi05.modeling_pi05 import PI05Policy
from lerobot.policies.rtc.configuration_rtc import RTCConfig
from lerobot.policies.rtc.modeling_rtc import RTCProcessor

from lerobot_flowcontrol.core import SteeringConfig
from lerobot_flowcontrol.policies.pi05_fc.modeling_pi05_fc import PI05FCPolicy
from lerobot_flowcontrol.policies.rtc import SteeredRTCProcessor
from lerobot_flowcontrol.policies.tiny import tiny_observation, tiny_pi_models

H, DELAY, TAU = 8, 2, 4


@pytest.fixture(scope="module")
def rtc_pair(pi05_ckpt, pi05_fc_ckpt):
    with tiny_pi_models():
        parent = PI05Policy.from_pretrained(pi05_ckpt)
        fc = PI05FCPolicy.from_pretrained(pi05_fc_ckpt)
        pre, _ = make_pre_post_processors(fc.config, pretrained_path=str(pi05_fc_ckpt))
    for p in (parent, fc):
        p.config.rtc_config = RTCConfig(enabled=True, execution_horizon=H, max_guidance_weight=10.0)
        p.init_rtc_processor()  # what lerobot-rollout --inference.type=rtc does
        p.eval()
    fc.config.steering = SteeringConfig(tau=TAU, dims=[0])
    obs = pre(tiny_observation(batch_size=1, seed=3))
    # A previous chunk's leftover that RTC pulls toward: -0.5 (normalised) on every entry.
    prev = torch.full((1, H, fc.config.max_action_dim), -0.5)
    return parent, fc, obs, prev


def _chunk(policy, obs, prev, seed=0, **kw):
    torch.manual_seed(seed)
    return policy.predict_action_chunk(dict(obs), inference_delay=DELAY, prev_chunk_left_over=prev, **kw)


def test_the_mixin_builds_the_composing_processor_where_lerobot_expects_one(rtc_pair):
    parent, fc, _, _ = rtc_pair
    assert type(parent.rtc_processor) is RTCProcessor
    assert isinstance(fc.rtc_processor, SteeredRTCProcessor)
    assert fc.model.rtc_processor is fc.rtc_processor  # the flow loop reads it from the model


def test_without_input_rtc_is_lerobots_bit_for_bit(rtc_pair):
    parent, fc, obs, prev = rtc_pair
    assert torch.equal(_chunk(parent, obs, prev), _chunk(fc, obs, prev))


def test_a_held_input_survives_rtc_from_the_inference_delay_on(rtc_pair):
    """Before: the steered entry followed RTC's previous chunk (-0.02 where the target was +0.8).
    Now the intent is written from step d on and RTC's guidance is off on the steered entries."""
    _, fc, obs, prev = rtc_pair
    target = fc.action_normalizer.unnormalize(torch.full((fc.action_dim,), 0.8))
    steered = _chunk(fc, obs, prev, steer_action=target)
    free = _chunk(fc, obs, prev)
    window = steered[0, DELAY : DELAY + TAU, 0]
    # RTC alone pulls the entry to the previous chunk's -0.5; with the input it flows from +0.8
    # (this tiny model's weights are random, so where it ends is not the target itself).
    assert free[0, DELAY : DELAY + TAU, 0].mean() < -0.2
    assert window.mean() > 0.5, window
    # The entries flow control does not touch are still guided by RTC toward the previous chunk.
    torch.testing.assert_close(steered[0, :DELAY, 1:], free[0, :DELAY, 1:], atol=0.1, rtol=0)
    assert (steered[0, :DELAY, 1:].mean() + 0.5).abs() < 0.1


def test_lerobot_rtc_is_what_the_composition_relies_on():
    """A LeRobot release that changes these fails here, not silently in a steered RTC rollout."""
    params = list(inspect.signature(RTCProcessor.denoise_step).parameters)
    assert params == [
        "self",
        "x_t",
        "prev_chunk_left_over",
        "inference_delay",
        "time",
        "original_denoise_step_partial",
        "execution_horizon",
    ]
    # LeRobot's Euler loop routes each step's velocity through the processor's denoise_step, by
    # these keywords (0.7 rewrote the loop; a loop that stops calling it bypasses the composition).
    calls = []

    class Recording(RTCProcessor):
        def denoise_step(self, **kwargs):
            calls.append(sorted(kwargs))
            return super().denoise_step(**kwargs)

    recorder = Recording(RTCConfig(enabled=True, execution_horizon=H))
    flow_matching.euler_integrate(
        lambda x_t, t: 0.5 * x_t,
        torch.randn(1, 16, 4),
        num_steps=3,
        rtc_processor=recorder,
        rtc_enabled=True,
        inference_delay=DELAY,
        prev_chunk_left_over=torch.zeros(1, H, 4),
        execution_horizon=H,
    )
    assert calls == [sorted(params[1:])] * 3
    assert hasattr(PI05Policy, "init_rtc_processor")
    # SteeredRTCProcessor leaves unmasked entries to LeRobot: with no mask it is LeRobot's call.
    proc = SteeredRTCProcessor(RTCConfig(enabled=True, execution_horizon=H))
    x = torch.randn(1, 16, 4, generator=torch.Generator().manual_seed(0))
    prev = torch.zeros(1, H, 4)

    def velocity(x_t):
        return 0.5 * x_t

    base = RTCProcessor(RTCConfig(enabled=True, execution_horizon=H)).denoise_step(
        x, prev, DELAY, 0.5, velocity
    )
    assert torch.equal(proc.denoise_step(x, prev, DELAY, 0.5, velocity), base)
    mask = torch.zeros(1, 16, 4, dtype=torch.bool)
    mask[:, 2:6, 0] = True
    with proc.without_guidance_on(mask):
        out = proc.denoise_step(x, prev, DELAY, 0.5, velocity)
    assert torch.equal(out[mask], velocity(x)[mask]) and torch.equal(out[~mask], base[~mask])
    assert proc.unguided is None


def test_smallflow_fc_has_rtc_as_pi05_has_it_and_the_harness_schedules_it():
    """The shipped state-only policy under RTC: LeRobot's switch (``rtc_config`` + ``init_rtc_processor``),
    guidance toward the previous chunk, and a closed-loop episode at a fixed inference delay."""
    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.rollouts import load_policy, observation_batch
    from lerobot_flowcontrol.experiments.rtc import run_rtc_episode
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    policy, pre, post = load_policy(str(checkpoint_path("two_block")))
    assert policy.supports_rtc() and policy.rtc_processor is None
    env = FlowControlPandaEnv("two_block", obs_images=False, max_episode_steps=40)
    obs, _ = env.reset(seed=0)
    policy.reset()
    batch = pre(observation_batch(obs, env))
    policy.observe(batch)
    prev = torch.full((1, H, policy.config.max_action_dim), -0.5)
    torch.manual_seed(0)
    plain = policy.predict_action_chunk(policy.history_batch(batch))
    policy.config.rtc_config = RTCConfig(enabled=True, execution_horizon=H, max_guidance_weight=10.0)
    policy.init_rtc_processor()
    try:
        assert isinstance(policy.model.rtc_processor, SteeredRTCProcessor)
        torch.manual_seed(0)
        guided = policy.predict_action_chunk(
            policy.history_batch(batch), inference_delay=DELAY, prev_chunk_left_over=prev
        )
        # RTC pulls the prefix toward the previous chunk, and leaves the tail to the policy.
        assert (guided[0, :DELAY] + 0.5).abs().mean() < (plain[0, :DELAY] + 0.5).abs().mean()
    finally:
        policy.config.rtc_config = None
        policy.init_rtc_processor()
    for rtc in (False, True):
        ep = run_rtc_episode(policy, pre, post, env, 0, rtc=rtc, delay=DELAY, key="left")
        assert len(ep.jumps) >= 3  # a chunk switch every n_action_steps steps
    assert policy.rtc_processor is None  # the harness leaves the policy as it found it


def test_smallflow_fc_fits_lerobots_chunk_contract_and_refuses_what_it_cannot_take():
    """LeRobot 0.7's RTC engine and remote serving ask chunk_inference_spec(); its default refuses the
    observation history smallflow_fc was trained with, which a chunk call fills with the current frame."""
    from lerobot.inference.rtc import validate_local_chunk_policy
    from lerobot.policies.chunk import ExecutionMode

    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.core.errors import InvalidInputError
    from lerobot_flowcontrol.experiments.rollouts import load_policy

    policy, _, _ = load_policy(str(checkpoint_path("two_block")))
    assert len(policy.config.obs_history) > 1
    spec = validate_local_chunk_policy(policy)  # what --inference.type=rtc checks before connecting
    assert spec.current_observation_only and ExecutionMode.RTC_GUIDED in spec.modes
    assert (spec.prediction_steps, spec.execution_steps) == (
        policy.config.chunk_size,
        policy.config.n_action_steps,
    )
    policy.config.action_history = 2  # conditions on executed actions, which a chunk call does not pass
    with pytest.raises(InvalidInputError, match="action_history"):
        policy.chunk_inference_spec()
