"""What LeRobot's runners were told on their command line.

A robot or teleop of the plugin never sees the runner's parsed config (``lerobot-record`` hands it
none), so the few values it must agree with are read from ``sys.argv`` here, in one way.
"""

from __future__ import annotations

import sys
from pathlib import Path

#: The runners that write a dataset a plugin robot should attach its steering log to.
RECORDING_RUNNERS = ("lerobot-record", "lerobot-rollout", "lerobot_record", "lerobot_rollout")


def flag_values(flags: tuple[str, ...], argv: list[str] | None = None) -> dict[str, str]:
    """The values of ``flags`` given as ``--flag=value`` or ``--flag value`` (the last one wins)."""
    argv = sys.argv if argv is None else argv
    found: dict[str, str] = {}
    for i, a in enumerate(argv):
        for flag in flags:
            if a.startswith(flag + "="):
                found[flag] = a.split("=", 1)[1]
            elif a == flag and i + 1 < len(argv):
                found[flag] = argv[i + 1]
    return found


def runner_name(argv: list[str] | None = None) -> str:
    """The running LeRobot CLI (``lerobot-record``), or the script's stem (``lerobot_record``)."""
    argv = sys.argv if argv is None else argv
    return Path(argv[0]).stem if argv else ""


def display_mode(argv: list[str] | None = None) -> str | None:
    """The runner's live display (``--display_data=true``): ``rerun`` (its default) or ``foxglove``;
    None when it shows nothing."""
    vals = flag_values(("--display_data", "--display_mode"), argv)
    if vals.get("--display_data", "false").lower() not in ("true", "1", "yes"):
        return None
    return vals.get("--display_mode", "rerun")
