"""LeRobot's async inference with flow control, on loopback: ``lerobot-flowcontrol policy-server``
in one process, ``robot-client`` with the simulated Panda and held keys in another. The user action
is made at the client (keys -> IK) and travels with the observation; the server steers with it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_flowcontrol.checkpoints import checkpoint_path

BIN = Path(sys.executable).parent


@pytest.fixture
def server(cli_env, tmp_path, free_port):
    port = free_port()
    proc = subprocess.Popen(
        [str(BIN / "lerobot-flowcontrol"), "policy-server", "--host=127.0.0.1", f"--port={port}", "--fps=15"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    for line in proc.stdout:
        if "listening on" in line:
            break
    else:
        pytest.fail(f"the policy server did not start (rc {proc.wait()})")
    yield port
    proc.terminate()
    proc.wait(timeout=20)


def _client(cli_env, tmp_path, port, *extra):
    cmd = [
        str(BIN / "lerobot-flowcontrol"),
        "robot-client",
        "--robot.type=flowcontrol_panda_sim",
        "--robot.task=two_block",
        "--robot.camera_names=[]",
        f"--server_address=127.0.0.1:{port}",
        "--policy_type=smallflow_fc",
        f"--pretrained_name_or_path={checkpoint_path('two_block')}",
        "--policy_device=cpu",
        "--actions_per_chunk=8",
        "--fps=15",
        "--task=put the block in the hole",
        *extra,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, env=cli_env(), cwd=tmp_path, timeout=180)


def test_a_held_key_at_the_client_takes_the_arm_to_the_left_block(cli_env, tmp_path, server):
    r = _client(cli_env, tmp_path, server, "--key_source=scripted:left_arrow@0-1.5", "--duration_s=10")
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    assert "reached block_left" in out, out[-3000:]
    assert "key-to-action latency over 2 key changes" in out, out[-3000:]  # the press and the release


def test_a_client_without_a_server_is_a_clear_error(cli_env, tmp_path, free_port):
    r = _client(cli_env, tmp_path, free_port(), "--duration_s=2")
    assert r.returncode != 0
    assert "did not take the session" in r.stdout + r.stderr, (r.stdout + r.stderr)[-2000:]


def test_a_steering_client_refuses_a_policy_that_cannot_be_steered_before_connecting(
    cli_env, tmp_path, free_port
):
    r = _client(cli_env, tmp_path, free_port(), "--key_source=scripted:", "--policy_type=act")
    assert r.returncode != 0
    assert "--policy_type=act" in r.stderr and "smallflow_fc" in r.stderr, r.stderr[-2000:]
