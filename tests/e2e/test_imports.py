"""Imports without side effects, checked in fresh interpreters."""

from __future__ import annotations

import json
import os
import subprocess
import sys

HEAVY = ("lerobot", "transformers", "mujoco", "pinocchio", "gymnasium")


def _run(code: str, **env) -> dict:
    base = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "FLOWCONTROL_TINY_PI")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**base, **env})
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_core_loads_no_lerobot_transformers_mujoco_or_pinocchio():
    out = _run(
        "import json, os, sys\n"
        "import lerobot_flowcontrol, lerobot_flowcontrol.core, lerobot_flowcontrol.core.strategy\n"
        f"print(json.dumps({{'heavy': [m for m in {HEAVY!r} if m in sys.modules],"
        " 'gl': os.environ.get('MUJOCO_GL')}))"
    )
    assert out == {"heavy": [], "gl": None}


def test_only_the_plugin_entry_module_registers():
    probe = (
        "import json, os, sys\n"
        "import gymnasium as gym\n"
        "from lerobot.policies.pi05 import modeling_pi05\n"
        "real = modeling_pi05.get_gemma_config\n"
        "import lerobot_flowcontrol.policies, lerobot_flowcontrol.teleop, lerobot_flowcontrol.experiments.rollouts\n"
        "from lerobot_flowcontrol.policies import key_sources\n"
        "before = {'gym': [i for i in gym.registry if i.startswith('gym_flowcontrol')],"
        " 'tiny': modeling_pi05.get_gemma_config is not real, 'keys': sorted(key_sources._BUILDERS)}\n"
        "import lerobot_policy_flowcontrol\n"
        "after = {'gym': len([i for i in gym.registry if i.startswith('gym_flowcontrol')]),"
        " 'tiny': modeling_pi05.get_gemma_config is not real, 'keys': sorted(key_sources._BUILDERS)}\n"
        "print(json.dumps({'before': before, 'after': after}))"
    )
    out = _run(probe, FLOWCONTROL_TINY_PI="1")
    assert out["before"] == {"gym": [], "tiny": False, "keys": []}
    from lerobot_flowcontrol.sim import SO101_TASKS
    from lerobot_flowcontrol.sim.tasks import TASKS

    # One gym id per task of each simulated robot (the Panda's four, the SO-101's two_block).
    assert out["after"] == {"gym": len(TASKS) + len(SO101_TASKS), "tiny": True, "keys": ["keys"]}


def test_the_command_line_lists_its_subcommands_without_loading_torch_or_lerobot():
    """``lerobot-flowcontrol --help`` builds the subcommand list from each subcommand module's
    names and helps; those modules import their libraries only when they run."""
    out = _run(
        "import contextlib, io, json, sys\n"
        "from lerobot_flowcontrol import cli\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n"
        "    try:\n"
        "        cli.main(['--help'])\n"
        "    except SystemExit as e:\n"
        "        code = e.code\n"
        "listed = [c for c in (*cli.COMMANDS, *cli.PASSTHROUGH) if c in buf.getvalue()]\n"
        f"print(json.dumps({{'heavy': [m for m in ('torch', *{HEAVY!r}) if m in sys.modules],"
        " 'code': code, 'listed': listed}))"
    )
    from lerobot_flowcontrol import cli

    assert out == {"heavy": [], "code": 0, "listed": [*cli.COMMANDS, *cli.PASSTHROUGH]}
