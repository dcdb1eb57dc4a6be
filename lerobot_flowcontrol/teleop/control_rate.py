"""The embodiment's control rate against the rate LeRobot was told to run at.

A policy trained at one rate and run at another (``lerobot-record``'s default is 30 fps) moves at the wrong speed in
joint-velocity space and sees its observation history at the wrong spacing; nothing would fail,
it would just act badly. So wherever LeRobot is given a rate (``--fps`` for ``lerobot-rollout``,
``--dataset.fps`` for ``lerobot-record``, or the fps of the dataset being written), a different
value is an error that names both.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
from pathlib import Path

from lerobot_flowcontrol.core.errors import EmbodimentMismatchError
from lerobot_flowcontrol.embodiment import Embodiment

RATE_FLAGS = ("--fps", "--dataset.fps")


def _rollout_default_fps() -> float:
    """``lerobot-rollout``'s own default ``--fps`` (read from its config, not assumed)."""
    from lerobot.rollout.configs import RolloutConfig

    return next(f.default for f in dataclasses.fields(RolloutConfig) if f.name == "fps")


def rates_from_argv(argv: list[str] | None = None) -> dict[str, float]:
    """The rates LeRobot runs at, by flag: those on the command line, and ``lerobot-rollout``'s
    default ``--fps`` when it was not given."""
    argv = sys.argv if argv is None else argv
    found: dict[str, float] = {}
    if (
        argv
        and Path(argv[0]).name == "lerobot-rollout"
        and not any(a == "--fps" or a.startswith("--fps=") for a in argv)
    ):
        found["--fps"] = float(_rollout_default_fps())
    for i, a in enumerate(argv):
        for flag in RATE_FLAGS:
            value = None
            if a.startswith(flag + "="):
                value = a.split("=", 1)[1]
            elif a == flag and i + 1 < len(argv):
                value = argv[i + 1]
            if value is not None:
                with contextlib.suppress(ValueError):  # LeRobot's own parser reports a malformed value
                    found[flag] = float(value)
    return found


def check_control_rate(
    embodiment: Embodiment,
    *,
    argv: list[str] | None = None,
    dataset_root: str | Path | None = None,
    what: str = "the policy",
) -> None:
    """Raise :class:`EmbodimentMismatchError` when LeRobot runs at a rate other than the embodiment's."""
    rates = dict(rates_from_argv(argv))
    if dataset_root is not None:
        info = Path(dataset_root) / "meta" / "info.json"
        if info.is_file():
            fps = json.loads(info.read_text()).get("fps")
            if fps is not None:
                rates[f"the dataset at {dataset_root}"] = float(fps)
    hz = embodiment.control_hz
    for where, fps in rates.items():
        if abs(fps - hz) > 1e-9:
            flag = "--dataset.fps" if where != "--fps" else "--fps"
            raise EmbodimentMismatchError(
                f"{where} is {fps:g} fps, but {what} acts for the {embodiment.name} embodiment, whose control rate "
                f"is {hz} Hz (the rate its policies were trained at): run with {flag}={hz}"
            )
