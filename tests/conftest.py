"""Shared fixtures: tiny but real LeRobot pi0 / pi0.5 checkpoints built offline, and the shipped policy.

Unit tests live in ``unit/`` (no subprocess; ``make test-fast``), end-to-end tests of the real CLIs
in ``e2e/``. The plugin is registered once here, as LeRobot's CLIs do by importing its entry module.
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import lerobot_policy_flowcontrol  # noqa: E402,F401  (registers the plugin, as LeRobot's CLIs do)


@pytest.fixture(scope="session")
def tiny_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("tiny")


@pytest.fixture(scope="session")
def tokenizer_dir(tiny_dir):
    from lerobot_flowcontrol.policies.tiny import make_local_tokenizer

    return make_local_tokenizer(tiny_dir / "tiny_tokenizer")


@pytest.fixture
def tiny():
    """Inside this fixture LeRobot's PI0/PI05 build at tiny size."""
    from lerobot_flowcontrol.policies.tiny import tiny_pi_models

    with tiny_pi_models() as spec:
        yield spec


@pytest.fixture(scope="session")
def pi05_ckpt(tiny_dir, tokenizer_dir):
    from lerobot_flowcontrol.policies.tiny import save_tiny_checkpoint

    return save_tiny_checkpoint(tiny_dir / "pi05", "pi05", seed=0, tokenizer_dir=tokenizer_dir)


@pytest.fixture(scope="session")
def pi0_ckpt(tiny_dir, tokenizer_dir):
    from lerobot_flowcontrol.policies.tiny import save_tiny_checkpoint

    return save_tiny_checkpoint(tiny_dir / "pi0", "pi0", seed=0, tokenizer_dir=tokenizer_dir)


@pytest.fixture(scope="session")
def pi05_fc_ckpt(tiny_dir, pi05_ckpt):
    from lerobot_flowcontrol.checkpoints.convert import convert_checkpoint
    from lerobot_flowcontrol.policies.tiny import tiny_pi_models

    with tiny_pi_models():
        return convert_checkpoint(pi05_ckpt, tiny_dir / "pi05_fc")


@pytest.fixture(scope="session")
def pi0_fc_ckpt(tiny_dir, pi0_ckpt):
    from lerobot_flowcontrol.checkpoints.convert import convert_checkpoint
    from lerobot_flowcontrol.policies.tiny import tiny_pi_models

    with tiny_pi_models():
        return convert_checkpoint(pi0_ckpt, tiny_dir / "pi0_fc")
