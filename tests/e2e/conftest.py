"""End-to-end tests: LeRobot's and the plugin's real CLIs in subprocesses."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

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


def _system_programs(**packages: str) -> dict[str, str]:
    """The paths of the programs named (as keywords, each giving its Debian package). A missing one
    fails the test, naming the apt-get line: a skip would let a CI whose install went wrong pass
    without the test."""
    found = {name: shutil.which(name) for name in packages}
    if missing := sorted({packages[name] for name, path in found.items() if not path}):
        pytest.fail(
            f"this test needs the Debian packages {', '.join(missing)}: apt-get install {' '.join(missing)} "
            "(.ci/run installs them)"
        )
    return found


def _run_until(
    cmd,
    until: str | tuple[str, ...],
    env,
    cwd,
    timeout_s: float = 400,
    sig: int = signal.SIGINT,
    after_s: float = 0.0,
) -> subprocess.CompletedProcess:
    """Run a CLI until it prints a line containing ``until`` (or one of them), then Ctrl-C it (and
    let it close); ``sig`` another signal (SIGKILL: a crash), ``after_s`` seconds after the line.

    For LeRobot's wall-clock loops (``lerobot-rollout --duration``): what the test waits for is
    counted in the loop's own steps, so a loaded machine makes it wait longer, not fail. Stopped
    after ``timeout_s`` however far it got."""
    # A shell that starts `make test &` in the background ignores SIGINT in it, and every child
    # inherits that: Python then installs no KeyboardInterrupt, and the Ctrl-C below would do
    # nothing. The CLI is exec'd with SIGINT's default restored (thread-safe, unlike preexec_fn).
    restore = "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); os.execvp(sys.argv[1], sys.argv[1:])"
    proc = subprocess.Popen(
        [sys.executable, "-c", restore, *cmd],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=cwd,
    )
    marks = (until,) if isinstance(until, str) else until
    lines = []
    watchdog = threading.Timer(timeout_s, proc.kill)
    watchdog.start()
    try:
        for line in proc.stdout:
            lines.append(line)
            if any(mark in line for mark in marks):
                time.sleep(after_s)
                proc.send_signal(sig)
                break
        rest, _ = proc.communicate(timeout=120)
    finally:
        watchdog.cancel()
        proc.kill()
    return subprocess.CompletedProcess(cmd, proc.returncode, "".join(lines) + (rest or ""), "")


@pytest.fixture(scope="session")
def run_until():
    return _run_until


@pytest.fixture(scope="session")
def system_programs():
    return _system_programs


@pytest.fixture
def cli_env():
    return _cli_env


@pytest.fixture
def free_port():
    return _free_port
