"""End-to-end tests: LeRobot's and the plugin's real CLIs in subprocesses."""

from __future__ import annotations

import os
import socket

import pytest


def _cli_env(**extra) -> dict[str, str]:
    """The environment of a CLI subprocess: offline, headless, tiny pi0 / pi0.5 (``FLOWCONTROL_TINY_PI``)."""
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env.update(FLOWCONTROL_TINY_PI="1", HF_HUB_OFFLINE="1", MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
    env.update(extra)
    return env


def _free_port() -> int:
    """A TCP port free on 127.0.0.1 now (for a CLI's server)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cli_env():
    return _cli_env


@pytest.fixture
def free_port():
    return _free_port
