"""The shipped small pi0.5 (``pi05_two_block``): a trained LeRobot PI05 in closed loop."""

from __future__ import annotations

import json

import pytest

from lerobot_flowcontrol.checkpoints import checkpoint_path
from lerobot_flowcontrol.policies.tokenizers import packaged_tokenizer

# Measured on these seeds with the shipped weights at 1 torch thread (docs/pi05-model-card.md has
# the 60-seed table); a retrain updates them.
SEEDS = range(500000, 500006)
AUTONOMOUS_SUCCESS = 3
# The pi0.5's closed loop turns on float sums that differ between CPUs, not only thread counts:
# the same packages at 1 thread gave 3 successes on the machine that measured them and 2 on an
# AMD EPYC with AVX-512. A retrain or a broken load moves the count by more than one.
AUTONOMOUS_SUCCESS_SLACK = 1
AUTONOMOUS_REACHED_RIGHT = 6
LEFT_REACHED = 6


@pytest.fixture
def one_thread():
    """The counts were measured at 1 thread; another count changes float sums and so episodes."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _shipped():
    from lerobot_flowcontrol.experiments.rollouts import load_policy

    return load_policy(str(checkpoint_path("pi05_two_block")))


def test_shipped_config_describes_the_model():
    """The checkpoint's own files say everything needed to build it: sizes, vocabulary, tokenizer."""
    path = checkpoint_path("pi05_two_block")
    cfg = json.loads((path / "config.json").read_text())
    assert cfg["type"] == "pi05_fc"
    assert cfg["backbone"]["vocab_size"] == len(packaged_tokenizer("flowcontrol:words"))
    assert cfg["prompt_state_features"] == ["observation.environment_state"]
    pre = json.loads((path / "policy_preprocessor.json").read_text())
    names = [s["registry_name"] for s in pre["steps"]]
    assert "flowcontrol_pi05_prompt_state" in names and "flowcontrol_tokenizer_processor" in names
    tok = next(s for s in pre["steps"] if s["registry_name"] == "flowcontrol_tokenizer_processor")
    assert tok["config"]["tokenizer_name"] == "flowcontrol:words"  # no path to carry
    assert sum(p.stat().st_size for p in path.iterdir()) < 4 * 2**20  # float16 weights


@pytest.mark.slow  # closed-loop episodes: in `make test`, not the unit loop
def test_shipped_pi05_seeded_success_count(one_thread):
    from lerobot_flowcontrol.experiments.rollouts import policy_env_kwargs, run_episode
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    policy, pre, post = _shipped()
    env = FlowControlPandaEnv("two_block", **policy_env_kwargs(policy))
    res = [run_episode(policy, pre, post, env, s) for s in SEEDS]
    got = [(r.seed, r.success, r.reached) for r in res]
    assert abs(sum(r.success for r in res) - AUTONOMOUS_SUCCESS) <= AUTONOMOUS_SUCCESS_SLACK, got
    assert sum(r.reached == "block_right" for r in res) == AUTONOMOUS_REACHED_RIGHT, got


@pytest.mark.slow
def test_shipped_pi05_follows_a_left_press(one_thread):
    from lerobot_flowcontrol.experiments.rollouts import (
        policy_env_kwargs,
        press_left_until_near_left_block,
        run_episode,
    )
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    policy, pre, post = _shipped()
    policy.config.steering.tau = 8
    env = FlowControlPandaEnv("two_block", **policy_env_kwargs(policy))
    res = [run_episode(policy, pre, post, env, s, operator=press_left_until_near_left_block()) for s in SEEDS]
    got = [(r.seed, r.reached, r.placed) for r in res]
    assert sum(r.reached == "block_left" for r in res) == LEFT_REACHED, got
    # Where the key goes, not how often the grasp then succeeds: the left placements on these seeds
    # were 0 on the machine that measured them and 2 on an AMD EPYC without AVX-512 (the 60-seed
    # table has the rate). Nothing is placed on the right: the key took every episode away from it.
    assert not any(r.placed == "right" for r in res), got
    assert all(r.steered_steps > 0 for r in res)


@pytest.mark.slow
def test_demo_runs_on_the_shipped_pi05(tmp_path):
    """`lerobot-flowcontrol demo --policy pi05_two_block`: the same table, plot and strip."""
    from lerobot_flowcontrol.experiments.demo import run_demo

    assert run_demo(out_dir=tmp_path, episodes=2, policy_path="pi05_two_block", taus=(8,)) == 0
    rows = json.loads((tmp_path / "two_block_sweep.json").read_text())["rows"]
    assert [r["condition"] for r in rows] == ["autonomous", "keyboard left tau=8"]
    assert all(r["episodes"] == 2 for r in rows)
    assert (tmp_path / "two_block_strip.png").stat().st_size > 10_000  # 160 px frames, not 32 px
