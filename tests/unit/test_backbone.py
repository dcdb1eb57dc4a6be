"""A small pi0.5 described by its config alone: backbone sizes, the packaged tokenizer, the state
prompt with object poses."""

from __future__ import annotations

import pytest
import torch
from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature
from lerobot.policies.factory import make_pre_post_processors
from lerobot.policies.pi05 import modeling_pi05
from lerobot.utils.constants import OBS_STATE

from lerobot_flowcontrol.core.errors import InvalidInputError, MissingInputError
from lerobot_flowcontrol.plugin import register
from lerobot_flowcontrol.policies.backbone import BackboneConfig
from lerobot_flowcontrol.policies.pi05_fc.modeling_pi05_fc import PI05FCPolicy
from lerobot_flowcontrol.policies.tiny import make_tiny_config, tiny_observation, tiny_stats
from lerobot_flowcontrol.policies.tokenizers import packaged_tokenizer

ENV_DIM = 6
VOCAB = len(packaged_tokenizer("flowcontrol:words"))


def _config(**kwargs):
    cfg = make_tiny_config(
        "pi05_fc",
        tokenizer_name="flowcontrol:words",
        backbone=BackboneConfig(
            width=96, depth=3, mlp_dim=160, head_dim=12, vision_width=16, vocab_size=VOCAB
        ),
        tokenizer_max_length=64,
        **kwargs,
    )
    cfg.input_features["observation.environment_state"] = PolicyFeature(
        type=FeatureType.ENV, shape=(ENV_DIM,)
    )
    cfg.normalization_mapping = {**cfg.normalization_mapping, "ENV": NormalizationMode.QUANTILES}
    return cfg


def _stats():
    stats = tiny_stats()
    stats["observation.environment_state"] = {
        k: v[:1].expand(ENV_DIM).clone() for k, v in stats[OBS_STATE].items()
    }
    return stats


def _obs(seed=0):
    obs = tiny_observation(batch_size=2, seed=seed)
    obs["observation.environment_state"] = torch.linspace(-0.9, 0.9, ENV_DIM).repeat(2, 1)
    return obs


def _token_embedding(policy):
    return policy.model.paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    register()
    out = tmp_path_factory.mktemp("small_pi05")
    cfg = _config(prompt_state_features=["observation.environment_state"])
    torch.manual_seed(0)
    policy = PI05FCPolicy(cfg)
    pre, post = make_pre_post_processors(cfg, dataset_stats=_stats())
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return policy, pre, out


def test_backbone_sizes_are_built_and_restored(saved):
    policy, _, _ = saved
    vlm = policy.model.paligemma_with_expert.paligemma
    assert vlm.model.language_model.embed_tokens.weight.shape == (VOCAB, 96)
    assert vlm.lm_head.weight.shape == (VOCAB, 96)
    assert vlm.model.vision_tower.config.hidden_size == 16
    assert vlm.model.multi_modal_projector.linear.out_features == 96
    assert len(vlm.model.language_model.layers) == 3
    assert sum(p.numel() for p in policy.parameters()) < 2_000_000
    # Outside the policy's __init__ LeRobot's own sizes are back.
    assert modeling_pi05.get_gemma_config("gemma_300m").width == 1024


def test_config_alone_loads_the_small_model(saved):
    """No patch is active here: config.json's backbone is all that builds the right sizes."""
    policy, pre, path = saved
    loaded = PI05FCPolicy.from_pretrained(path)
    assert loaded.config.backbone == policy.config.backbone
    for (name, a), (_, b) in zip(policy.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    pre2, _ = make_pre_post_processors(loaded.config, pretrained_path=str(path))
    batch, batch2 = pre(_obs()), pre2(_obs())
    assert torch.equal(batch["observation.language.tokens"], batch2["observation.language.tokens"])
    noise = torch.randn(2, 16, 32, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        a = policy.predict_action_chunk(batch, noise=noise.clone())
        b = loaded.predict_action_chunk(batch2, noise=noise.clone())
    assert torch.equal(a, b)


def test_state_prompt_holds_the_object_poses(saved):
    _, pre, _ = saved
    obs = _obs()
    batch = pre(obs)
    tok = packaged_tokenizer("flowcontrol:words")
    ids = batch["observation.language.tokens"][0][batch["observation.language.attention_mask"][0]]
    text = tok.decode(ids.tolist())
    state = text.split("state :")[1].split(";")[0].split()
    assert len(state) == 8 + ENV_DIM  # one token per robot-state dim, then per object-pose dim
    # The env features enter normalised: -0.9..0.9 over [-1, 1] quantiles spread over the bins.
    env_bins = [int(s) for s in state[8:]]
    assert env_bins == sorted(env_bins) and env_bins[0] < 40 and env_bins[-1] > 215
    # observation.state itself stays the robot's (8-D, normalised), as steering reads it.
    assert batch[OBS_STATE].shape == (2, 8)
    # Another object pose gives another prompt.
    obs2 = _obs()
    obs2["observation.environment_state"] = -obs2["observation.environment_state"]
    assert not torch.equal(batch["observation.language.tokens"], pre(obs2)["observation.language.tokens"])


def test_state_prompt_with_the_tcp():
    """tcp_features: three more prompt tokens, the TCP by forward kinematics of the raw joints."""
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    cfg = _config(prompt_state_features=["observation.environment_state"], tcp_features=True)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=_stats())
    tok = packaged_tokenizer("flowcontrol:words")
    env = FlowControlPandaEnv("two_block", obs_images=False)

    def tcp_bins(seed):
        env.reset(seed=seed)
        obs = _obs()
        obs[OBS_STATE] = torch.from_numpy(env.q.astype("float32")).new_zeros(2, 8)
        obs[OBS_STATE][:, :7] = torch.from_numpy(env.q).float()
        batch = pre(obs)
        ids = batch["observation.language.tokens"][0][batch["observation.language.attention_mask"][0]]
        state = tok.decode(ids.tolist()).split("state :")[1].split(";")[0].split()
        assert len(state) == 8 + ENV_DIM + 3
        return [int(s) for s in state[-3:]]

    home = tcp_bins(0)
    x, y, z = env.tcp_pos  # (p - workspace centre) / 0.25 m over 256 bins of [-1, 1]
    centre = env.embodiment.workspace_center
    want = [int((v - c) / 0.25 * 128 + 128) for v, c in zip((x, y, z), centre, strict=True)]
    assert all(abs(a - b) <= 1 for a, b in zip(home, want, strict=True)), (home, want)


def test_state_prompt_with_relative_positions():
    """relative_positions: after the TCP, each listed position of the env state minus the TCP, at
    the TCP's scale (its own tokens: the raw env state, not its normalised value); refused without
    the TCP or beyond the env state."""
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    cfg = _config(
        prompt_state_features=["observation.environment_state"],
        tcp_features=True,
        relative_positions=[[0, 3], [3, 2]],
    )
    pre, _ = make_pre_post_processors(cfg, dataset_stats=_stats())
    tok = packaged_tokenizer("flowcontrol:words")
    env = FlowControlPandaEnv("two_block", obs_images=False)
    env.reset(seed=0)
    obs = _obs()
    obs[OBS_STATE] = torch.zeros(2, 8)
    obs[OBS_STATE][:, :7] = torch.from_numpy(env.q).float()
    target = torch.tensor([0.55, 0.1, 0.02, 0.50, -0.05])
    obs["observation.environment_state"] = torch.cat([target, torch.zeros(ENV_DIM - 5)]).repeat(2, 1)
    batch = pre(obs)
    ids = batch["observation.language.tokens"][0][batch["observation.language.attention_mask"][0]]
    state = tok.decode(ids.tolist()).split("state :")[1].split(";")[0].split()
    assert len(state) == 8 + ENV_DIM + 3 + 5
    tcp = torch.from_numpy(env.tcp_pos).float()
    rel = torch.cat([target[:3] - tcp, target[3:] - tcp[:2]]) / 0.25
    want = [int(v * 128 + 128) for v in rel.clamp(-1, 1).tolist()]
    got = [int(s) for s in state[-5:]]
    assert all(abs(a - b) <= 1 for a, b in zip(got, want, strict=True)), (got, want)
    with pytest.raises(InvalidInputError, match="tcp_features"):
        _config(relative_positions=[[0, 3]])
    bad = _config(tcp_features=True, relative_positions=[[5, 3]])
    with pytest.raises(InvalidInputError, match="6 dims"):
        make_pre_post_processors(bad, dataset_stats=_stats())


def test_state_prompt_errors_name_what_to_do(saved):
    _, pre, _ = saved
    obs = _obs()
    del obs["observation.environment_state"]
    with pytest.raises(MissingInputError, match="observation.environment_state"):
        pre(obs)
    cfg = _config(prompt_state_features=["observation.environment_state"])
    cfg.tokenizer_max_length = 24
    with pytest.raises(InvalidInputError, match="tokenizer_max_length"):
        make_pre_post_processors(cfg, dataset_stats=_stats())
    cfg = _config(prompt_state_features=["observation.nothing"])
    with pytest.raises(InvalidInputError, match="observation.nothing"):
        make_pre_post_processors(cfg, dataset_stats=_stats())


def test_fourier_number_rows_are_ordinal_and_stay_fixed_in_training(saved, tmp_path):
    """number_embedding=fourier: the bin tokens' rows are a smooth function of the bin, survive an
    optimiser step on the policy's loss (the other rows move), and come back from config.json."""
    _, pre, _ = saved
    cfg = _config(prompt_state_features=["observation.environment_state"])
    cfg.backbone.number_embedding = "fourier"
    torch.manual_seed(0)
    policy = PI05FCPolicy(cfg)
    emb = _token_embedding(policy)
    tok = packaged_tokenizer("flowcontrol:words")
    ids = tok.convert_tokens_to_ids([str(i) for i in range(256)])
    rows = torch.nn.functional.normalize(emb.detach()[ids], dim=1)
    near, far = (rows[1:] * rows[:-1]).sum(1), (rows[:128] * rows[128:]).sum(1)
    assert near.min() > 0.8 and far.abs().mean() < 0.3, (near.min(), far.abs().mean())
    before = emb.detach().clone()
    batch = pre(_obs())
    batch["action"] = torch.randn(2, cfg.chunk_size, 8)
    optimizer = cfg.get_optimizer_preset().build(policy.parameters())  # lerobot-train's AdamW
    for _ in range(3):
        loss, _ = policy.forward(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
    # The gradient is zeroed; only AdamW's decoupled decay acts, the same factor on every row.
    ratio = emb.detach()[ids] / before[ids]
    assert float(ratio.std()) < 1e-6 and 0.99 < float(ratio.mean()) <= 1.0, (ratio.std(), ratio.mean())
    others = [i for i in range(VOCAB) if i not in set(ids)]
    assert not torch.allclose(emb.detach()[others], before[others] * ratio.mean())
    policy.save_pretrained(tmp_path)
    loaded = PI05FCPolicy.from_pretrained(tmp_path)
    assert loaded.config.backbone.number_embedding == "fourier"
    loaded_emb = _token_embedding(loaded)
    assert torch.equal(loaded_emb.detach(), emb.detach())


def test_fourier_number_rows_with_a_frozen_vlm_and_their_errors():
    """train_expert_only (the fine-tune config) freezes the embedding: the rows are written, no
    hook is needed; pi0 has no number tokens to fix; a tokenizer without the numbers is refused."""
    from lerobot_flowcontrol.policies.backbone import fix_number_embeddings
    from lerobot_flowcontrol.policies.tokenizers import number_token_ids

    cfg = _config(train_expert_only=True)
    cfg.backbone.number_embedding = "fourier"
    policy = PI05FCPolicy(cfg)
    emb = _token_embedding(policy)
    assert not emb.requires_grad
    assert number_token_ids("flowcontrol:words", 256) == list(range(4, 260))
    with pytest.raises(InvalidInputError, match="vocab_size"):
        fix_number_embeddings(torch.nn.Embedding(100, 8), list(range(4, 260)))
    with pytest.raises(InvalidInputError, match="distinct"):
        fix_number_embeddings(torch.nn.Embedding(300, 8), [4] * 256)
    with pytest.raises(InvalidInputError, match="pi05_fc"):
        make_tiny_config("pi0_fc", backbone=BackboneConfig(number_embedding="fourier"))


def test_backbone_validation():
    with pytest.raises(InvalidInputError, match="number_embedding"):
        BackboneConfig(number_embedding="sinusoid").validate()
    with pytest.raises(InvalidInputError, match="vocab_size"):
        BackboneConfig(vocab_size=2).validate()
    with pytest.raises(InvalidInputError, match="num_kv_heads"):
        BackboneConfig(num_heads=8, num_kv_heads=3).validate()
