"""pi05_fc / pi0_fc on LeRobot's real PI05 / PI0 classes at tiny size."""

from __future__ import annotations

import json
import shutil
import warnings

import pytest
import torch
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.policies.pi0.modeling_pi0 import PI0Policy
from lerobot.policies.pi05.modeling_pi05 import PI05Policy

from lerobot_flowcontrol.core import SteeringConfig
from lerobot_flowcontrol.core.errors import SteeringUnavailableError, WeightsNotLoadedError
from lerobot_flowcontrol.core.normalization import ActionNormalizer
from lerobot_flowcontrol.policies.pi0_fc.modeling_pi0_fc import PI0FCPolicy
from lerobot_flowcontrol.policies.pi05_fc.modeling_pi05_fc import PI05FCPolicy
from lerobot_flowcontrol.policies.tiny import tiny_observation, tiny_pi_models

BATCH = 8

CASES = {"pi05": (PI05Policy, PI05FCPolicy), "pi0": (PI0Policy, PI0FCPolicy)}


@pytest.fixture(scope="module")
def _built(pi05_ckpt, pi05_fc_ckpt, pi0_ckpt, pi0_fc_ckpt):
    """Each parent / fc pair loaded once per module (loading is most of these tests' time)."""
    built = {}
    with tiny_pi_models():
        for kind, (parent_cls, fc_cls) in CASES.items():
            parent_path, fc_path = (pi05_ckpt, pi05_fc_ckpt) if kind == "pi05" else (pi0_ckpt, pi0_fc_ckpt)
            parent = parent_cls.from_pretrained(parent_path)
            fc = fc_cls.from_pretrained(fc_path)
            pre, _ = make_pre_post_processors(fc.config, pretrained_path=str(fc_path))
            built[kind] = (parent, fc, pre, fc.action_normalizer)
    return built


@pytest.fixture
def loaded(request, _built):
    """A pair in its as-loaded steering state (the tests change steering settings and inputs)."""
    parent, fc, pre, normalizer = _built[request.param]
    fc.config.steering = SteeringConfig()
    fc.set_action_normalizer(normalizer)
    fc.clear_steering()
    fc.steering_source = None
    fc.reset()
    parent.reset()
    obs = pre(tiny_observation(batch_size=BATCH, seed=1))
    noise = torch.randn(
        BATCH, fc.config.chunk_size, fc.config.max_action_dim, generator=torch.Generator().manual_seed(2)
    )
    return parent, fc, obs, noise


def _target_action(fc, value=-1.0):
    """A raw action whose normalised value is ``value`` on every dim."""
    return fc.action_normalizer.unnormalize(torch.full((fc.action_dim,), value))


@pytest.mark.parametrize("loaded", ["pi05", "pi0"], indirect=True)
def test_unsteered_is_bit_identical_to_parent(loaded):
    parent, fc, obs, noise = loaded
    ref = parent.predict_action_chunk(obs, noise=noise.clone())
    assert torch.equal(fc.predict_action_chunk(obs, noise=noise.clone()), ref)
    # tau = 0 with an input is "no steering" too.
    fc.config.steering = SteeringConfig(tau=0)
    assert torch.equal(
        fc.predict_action_chunk(obs, noise=noise.clone(), steer_action=_target_action(fc)), ref
    )
    assert fc.last_steering_diagnostics is None
    # Same seed, no explicit noise: the same actions as the parent.
    torch.manual_seed(5)
    a = parent.predict_action_chunk(obs)
    torch.manual_seed(5)
    assert torch.equal(fc.predict_action_chunk(obs), a)


@pytest.mark.parametrize("loaded", ["pi05", "pi0"], indirect=True)
def test_set_one_joint_moves_its_first_tau_steps(loaded):
    _, fc, obs, noise = loaded
    base = fc.predict_action_chunk(obs, noise=noise.clone())
    u = _target_action(fc, -1.0)

    def shift(tau, k=0):
        fc.config.steering = SteeringConfig(mode="set", tau=tau, dims=[0], perturb_steps=k)
        out = fc.predict_action_chunk(obs, noise=noise.clone(), steer_action=u)
        # Positive = moved toward the (negative) target.
        return base - out, fc.last_steering_diagnostics

    d8, diag8 = shift(8)
    steered = d8[:, :8, 0].mean()
    assert steered > 0.5, "joint 0's first 8 steps should move toward the target"
    assert d8[:, :8, 1:].abs().mean() < 0.25 * steered  # other joints much less
    assert d8[:, 8:, 0].abs().mean() < 0.25 * steered  # later steps much less
    # Distance to the injected IC shrinks compared with the unsteered chunk.
    assert (fc.action_normalizer is not None) and (base[:, :8, 0] + 1).abs().mean() > (
        base[:, :8, 0] - d8[:, :8, 0] + 1
    ).abs().mean()
    d16, _ = shift(16)
    assert d16[:, :, 0].sum() > d8[:, :, 0].sum()  # more of the chunk moves for larger tau
    d8k, diag8k = shift(8, k=4)
    assert d8k[:, :8, 0].mean() > steered  # the K-step perturbation pushes further
    assert diag8k.alignment.mean() > diag8.alignment.mean()
    assert diag8.displacement.shape == (BATCH,) and (diag8.displacement > 0).all()


@pytest.mark.parametrize("loaded", ["pi05"], indirect=True)
def test_steering_input_paths_and_replanning(loaded):
    _, fc, obs, noise = loaded
    fc.config.steering = SteeringConfig(tau=8, dims=[0])
    u = _target_action(fc)
    torch.manual_seed(0)
    explicit = fc.predict_action_chunk(obs, steer_action=u)
    fc.set_steering(u)
    torch.manual_seed(0)
    held = fc.predict_action_chunk(obs)
    assert torch.equal(explicit, held)
    fc.clear_steering()
    state = {"u": None}
    fc.steering_source = lambda observation: state["u"]
    fc.reset()
    torch.manual_seed(0)
    first = fc.select_action(obs)  # no key: unsteered chunk queued
    assert fc.last_steering_diagnostics is None
    assert len(fc._action_queue) == fc.config.n_action_steps - 1
    state["u"] = u  # key pressed: the queue is dropped and a steered chunk made at once
    second = fc.select_action(obs)
    assert fc.last_steering_diagnostics is not None
    assert len(fc._action_queue) == fc.config.n_action_steps - 1
    third = fc.select_action(obs)  # unchanged input: keeps popping the queue
    assert len(fc._action_queue) == fc.config.n_action_steps - 2
    assert first.shape == second.shape == third.shape == (BATCH, fc.action_dim)
    fc.steering_source = None


@pytest.mark.parametrize("loaded", ["pi05"], indirect=True)
def test_bad_steering_inputs(loaded):
    _, fc, obs, noise = loaded
    fc.config.steering = SteeringConfig(tau=8)
    with pytest.raises(ValueError, match="policy's action has 8"):
        fc.predict_action_chunk(obs, steer_action=torch.zeros(5))
    bad = torch.zeros(8)
    bad[2] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        fc.predict_action_chunk(obs, steer_action=bad)
    fc.config.steering = SteeringConfig(tau=8, on_invalid="ignore")
    ref = fc.predict_action_chunk(obs, noise=noise.clone())
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        out = fc.predict_action_chunk(obs, noise=noise.clone(), steer_action=bad)
    assert any("ignored" in str(x.message) for x in w)
    assert torch.equal(out, ref)
    fc.config.steering = SteeringConfig(tau=8, dims=[8])
    with pytest.raises(ValueError, match="outside the action"):
        fc.predict_action_chunk(obs, steer_action=torch.zeros(8))
    fc.set_action_normalizer(None)
    fc.config.steering = SteeringConfig(tau=8)
    with pytest.raises(SteeringUnavailableError, match="action statistics"):
        fc.predict_action_chunk(obs, steer_action=torch.zeros(8))
    # Already-normalised input needs no statistics.
    out = fc.predict_action_chunk(obs, steer_action=torch.zeros(8), steer_normalized=True)
    assert out.shape[-1] == 8


def test_normaliser_comes_from_the_checkpoint(tiny, pi05_fc_ckpt):
    fc = PI05FCPolicy.from_pretrained(pi05_fc_ckpt)
    norm = fc.action_normalizer
    assert isinstance(norm, ActionNormalizer) and norm.mode == "QUANTILES"
    q01, q99 = norm.stats["q01"], norm.stats["q99"]
    torch.testing.assert_close(norm.normalize(q01), -torch.ones(8))
    torch.testing.assert_close(norm.normalize(q99), torch.ones(8))
    x = torch.randn(8)
    torch.testing.assert_close(norm.unnormalize(norm.normalize(x)), x)
    ms = ActionNormalizer(mode="MEAN_STD", stats={"mean": torch.ones(2), "std": 2 * torch.ones(2)})
    torch.testing.assert_close(ms.normalize(torch.tensor([3.0, 1.0])), torch.tensor([1.0, 0.0]))


def test_silent_random_init_becomes_a_loud_error(tiny, pi05_fc_ckpt, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(pi05_fc_ckpt, broken)
    cfg = json.loads((broken / "config.json").read_text())
    cfg["max_action_dim"] = 16  # the weights were saved for 32
    (broken / "config.json").write_text(json.dumps(cfg))
    parent_cfg = dict(cfg, type="pi05")
    (tmp_path / "parent").mkdir()
    shutil.copy(broken / "model.safetensors", tmp_path / "parent")
    (tmp_path / "parent" / "config.json").write_text(
        json.dumps(
            {
                k: v
                for k, v in parent_cfg.items()
                if k
                not in ("steering", "tokenizer_name", "replan_on_steering_change", "check_weights_loaded")
            }
        )
    )
    silently_random = PI05Policy.from_pretrained(tmp_path / "parent")  # LeRobot: a warning only
    assert silently_random is not None
    with pytest.raises(WeightsNotLoadedError, match="randomly initialised"):
        PI05FCPolicy.from_pretrained(broken)


def test_policy_path_loading_picks_the_fc_class(tiny, pi05_fc_ckpt, pi0_fc_ckpt):
    from lerobot.configs import PreTrainedConfig

    for path, cls in ((pi05_fc_ckpt, PI05FCPolicy), (pi0_fc_ckpt, PI0FCPolicy)):
        cfg = PreTrainedConfig.from_pretrained(path)
        assert get_policy_class(cfg.type) is cls
        assert cfg.steering.tau == 8 and cfg.steering.mode == "set"


@pytest.mark.parametrize("loaded", ["pi05", "pi0"], indirect=True)
def test_lerobot_flow_loop_is_what_the_velocity_hook_relies_on(loaded):
    """What ``policies/steerable.py`` states it relies on in LeRobot's flow loop, checked on the real
    classes: a LeRobot release that changes one of these fails here, not silently in steering."""
    _, fc, obs, noise = loaded
    fc.check_flow_loop(obs, noise)  # raises, naming what changed
    # select_action pops from the parent's _action_queue.
    fc.reset()
    assert len(fc._action_queue) == 0
    fc.select_action(obs)
    assert len(fc._action_queue) == fc.config.n_action_steps - 1
    assert "denoise_step" not in fc.flow_module.__dict__


@pytest.mark.parametrize("loaded", ["pi05"], indirect=True)
def test_the_flow_loop_check_names_a_loop_steering_cannot_rely_on(loaded, monkeypatch):
    _, fc, obs, noise = loaded
    monkeypatch.setattr(PI05FCPolicy, "num_flow_steps", property(lambda self: 3))
    with pytest.raises(SteeringUnavailableError, match="10 denoise_step calls for 3 Euler steps"):
        fc.check_flow_loop(obs, noise)
