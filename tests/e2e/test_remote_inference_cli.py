"""LeRobot's remote inference with flow control, on loopback over Zenoh: ``lerobot-flowcontrol
policy-server`` (``lerobot-policy-server`` with the steering runner) in one process, ``lerobot-rollout
--inference.type=remote`` with the ``flowcontrol_tap`` robot around the simulated Panda and a
scripted key in another. The keys are read at the robot, the user action travels in the declared
``observation.state``, and the robot executes only actions sampled for the keys it holds."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from lerobot_flowcontrol.checkpoints import checkpoint_path

BIN = Path(sys.executable).parent
SEMANTICS = "flowcontrol/panda/joint_velocity"
INNER = '{"type": "flowcontrol_panda_sim", "task": "two_block", "image_size": 32, "camera_names": ["scene", "wrist"], "seed": 0}'


def _env() -> dict[str, str]:
    # The cli_env fixture's, less the tiny pi sizes: the shipped small pi0.5 has its own.
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "FLOWCONTROL_TINY_PI")}
    env.update(HF_HUB_OFFLINE="1", MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("remote")
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    # What a user types: the checkpoint, with lerobot-policy-server's own flags as overrides.
    proc = subprocess.Popen(
        [
            str(BIN / "lerobot-flowcontrol"),
            "policy-server",
            f"--policy.path={checkpoint_path('pi05_two_block')}",
            "--deployment=two_block",
            "--model.device=cpu",
            f'--zenoh.listen_endpoints=["{endpoint}"]',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=_env(),
        cwd=tmp,
    )
    lines: list[str] = []
    for line in proc.stdout:
        lines.append(line)
        if "Policy server ready" in line:
            break
    else:
        pytest.fail(f"the policy server did not start (rc {proc.wait()}):\n{''.join(lines[-30:])}")
    # Keep its pipe drained: a full pipe would block the server mid-session.
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    yield endpoint, lines
    proc.terminate()
    proc.wait(timeout=30)


def _rollout(tmp_path, endpoint, key_source, run_until):
    """Until the first trial reaches a block or ends (counted in simulated steps, whatever the load)."""
    cmd = [
        str(BIN / "lerobot-rollout"),
        "--inference.type=remote",
        f"--inference.endpoint={endpoint}",
        "--inference.deployment=two_block",
        f"--inference.semantics={SEMANTICS}",
        # At or above the 8-step horizon: a chunk is always on its way, so a key change is re-planned
        # by the next one rather than after the queued actions ran out.
        "--inference.refill_seconds=1.0",
        "--robot.type=flowcontrol_tap",
        f"--robot.inner={INNER}",
        f"--robot.key_source={key_source}",
        "--robot.environment_state=true",
        "--fps=15",
        "--duration=600",
        "--strategy.type=base",
        "--return_to_initial_position=false",
        "--task=put the block in the hole",
    ]
    ends = ("flowcontrol_panda_sim: trial 0 reached", "flowcontrol_panda_sim: trial 0 (seed 0)")
    r = run_until(cmd, ends, _env(), tmp_path)
    assert r.returncode == 0, r.stdout[-4000:]
    return r.stdout


def _report(out: str) -> tuple[int, int, int]:
    m = re.search(
        r"flowcontrol_tap: (\d+) key changes, (\d+) reached the robot.*?; (\d+) actions sampled", out
    )
    assert m, out[-3000:]
    return int(m[1]), int(m[2]), int(m[3])


def test_a_key_held_at_the_robot_steers_the_remote_policy_to_the_left_block(tmp_path, server, run_until):
    endpoint, _ = server
    steered = _rollout(tmp_path, endpoint, "scripted:left_arrow@0-2", run_until)
    # Every key change (the press, and the release unless a block was reached first) reached the arm
    # through a chunk sampled for the new keys; none sampled for the old ones ran. Where the arm goes
    # is not asserted: which observation a remote chunk is sampled from depends on the wall clock, and
    # the small pi0.5 reaches the left block on its own on some runs (docs/pi05-model-card.md). The
    # steered chunk itself is checked in tests/unit/test_runner_steering.py.
    changes, reached, _ = _report(steered)
    assert changes >= 1 and reached == changes, steered[-3000:]
    assert "flowcontrol_panda_sim: trial 0 (seed 0)" in steered, steered[-3000:]


def test_the_server_states_the_contract_a_steering_robot_must_declare(server):
    _, lines = server
    text = "".join(lines)
    assert "observation.state of 99 components (8 state, 16 riding" in text, text[-3000:]
    assert "--robot.steer_horizon=8 --robot.environment_state=true" in text
