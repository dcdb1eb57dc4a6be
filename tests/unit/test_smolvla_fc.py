"""``smolvla_fc`` on a tiny but real LeRobot SmolVLA (its VLM a local SmolVLM2 directory built with
transformers' own classes): bit-identical without input, steered with one, loud on weights that
do not fit, and the flow loop what the velocity hook relies on."""

from __future__ import annotations

import json

import pytest
import torch
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy

from lerobot_flowcontrol.checkpoints.convert import convert_checkpoint
from lerobot_flowcontrol.core.errors import WeightsNotLoadedError
from lerobot_flowcontrol.policies.smolvla_fc.modeling_smolvla_fc import SmolVLAFCPolicy
from lerobot_flowcontrol.policies.tiny import make_tiny_smolvlm, save_tiny_smolvla_checkpoint


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    root = tmp_path_factory.mktemp("smolvla")
    vlm = make_tiny_smolvlm(root / "tiny_smolvlm")
    parent = save_tiny_smolvla_checkpoint(root / "smolvla", vlm, seed=0)
    return vlm, parent, convert_checkpoint(parent, root / "smolvla_fc")


@pytest.fixture(scope="module")
def loaded(ckpts):
    _, parent_dir, fc_dir = ckpts
    parent = SmolVLAPolicy.from_pretrained(parent_dir).eval()
    fc = get_policy_class("smolvla_fc").from_pretrained(fc_dir).eval()
    pre, _ = make_pre_post_processors(fc.config, pretrained_path=str(fc_dir))
    g = torch.Generator().manual_seed(0)
    obs = pre(
        {
            "observation.images.scene": torch.rand(1, 3, 32, 32, generator=g),
            "observation.state": torch.rand(1, 8, generator=g) * 2 - 1,
            "task": ["put the block in the hole"],
        }
    )
    return parent, fc, obs


def _chunk(policy, obs, seed, **kwargs):
    torch.manual_seed(seed)
    return policy.predict_action_chunk(dict(obs), **kwargs)


def test_convert_writes_the_fc_type_and_every_weight_loads(ckpts, loaded):
    _, _, fc_dir = ckpts
    assert json.loads((fc_dir / "config.json").read_text())["type"] == "smolvla_fc"
    _, fc, _ = loaded
    assert isinstance(fc, SmolVLAFCPolicy) and isinstance(fc, SmolVLAPolicy)
    assert fc.action_normalizer is not None and fc.steering_state.state_normalizer is not None


def test_unsteered_smolvla_fc_is_bit_identical_to_smolvla(loaded):
    parent, fc, obs = loaded
    assert torch.equal(_chunk(parent, obs, 3), _chunk(fc, obs, 3))
    parent.reset()
    fc.reset()
    torch.manual_seed(5)
    a = [parent.select_action(dict(obs)) for _ in range(10)]  # crosses a chunk boundary (8 steps)
    torch.manual_seed(5)
    b = [fc.select_action(dict(obs)) for _ in range(10)]
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def test_a_steering_input_moves_the_first_tau_steps_toward_it(loaded):
    _, fc, obs = loaded
    tau = fc.config.steering.tau
    free = _chunk(fc, obs, 7)
    target = torch.full((8,), 0.4)  # robot units; the chunk is in the policy's normalised space
    goal = fc.normalize_steering_action(target)[:2]
    steered = _chunk(fc, obs, 7, steer_action=target, steer_dims=[0, 1])
    head = slice(0, tau)
    assert (steered[0, head, :2] - goal).abs().mean() < 0.5 * (free[0, head, :2] - goal).abs().mean()
    assert fc.last_steering_diagnostics is not None


def test_select_action_steers_and_replans_when_the_input_changes(loaded):
    """SmolVLA's own select_action samples through a private method; smolvla_fc routes it through
    predict_action_chunk so a queued chunk is a steered one."""
    _, fc, obs = loaded
    inputs = iter([None, None, torch.full((8,), 0.4), torch.full((8,), 0.4)])
    fc.steering_source = lambda observation: next(inputs)
    try:
        fc.reset()
        torch.manual_seed(0)
        fc.select_action(dict(obs))
        fc.select_action(dict(obs))
        assert fc.count_queued_actions() == fc.config.n_action_steps - 2
        fc.select_action(dict(obs))  # the input appeared: the queue was dropped and re-planned
        assert fc.count_queued_actions() == fc.config.n_action_steps - 1
        assert fc.last_steering_diagnostics is not None
    finally:
        fc.steering_source = None


def test_weights_that_do_not_fit_are_a_loud_error(ckpts, tmp_path):
    _, parent_dir, _ = ckpts
    wrong = tmp_path / "wrong"
    convert_checkpoint(parent_dir, wrong, check=False)
    cfg = json.loads((wrong / "config.json").read_text())
    cfg["num_expert_layers"] = 1  # a different expert: its weights are not in the file
    (wrong / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(WeightsNotLoadedError, match="randomly initialised"):
        SmolVLAFCPolicy.from_pretrained(wrong)


def test_smolvla_flow_loop_is_what_the_velocity_hook_relies_on(loaded):
    _, fc, obs = loaded
    noise = torch.randn(
        1, fc.config.chunk_size, fc.config.max_action_dim, generator=torch.Generator().manual_seed(1)
    )
    fc.check_flow_loop(dict(obs), noise)  # raises, naming what changed
    assert "denoise_step" not in fc.flow_module.__dict__
