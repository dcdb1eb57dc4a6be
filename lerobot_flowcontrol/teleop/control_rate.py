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

from .runner_args import flag_values

RATE_FLAGS = ("--fps", "--dataset.fps")


def _runner_defaults() -> dict[str, tuple[str, float]]:
    """Each runner's own default rate, by program: (flag, fps), read from LeRobot's configs."""
    from lerobot.configs.dataset import DatasetRecordConfig
    from lerobot.rollout.configs import RolloutConfig

    def default(cls, name: str) -> float:
        return float(next(f.default for f in dataclasses.fields(cls) if f.name == name))

    return {
        "lerobot-record": ("--dataset.fps", default(DatasetRecordConfig, "fps")),
        "lerobot-rollout": ("--fps", default(RolloutConfig, "fps")),
    }


def rates_from_argv(argv: list[str] | None = None) -> dict[str, float]:
    """The rates LeRobot runs at, by flag: those on the command line, else the runner's default."""
    argv = sys.argv if argv is None else argv
    found: dict[str, float] = {}
    prog = Path(argv[0]).name if argv else ""
    if prog in ("lerobot-record", "lerobot-rollout"):
        flag, fps = _runner_defaults()[prog]
        found[flag] = fps
    for flag, value in flag_values(RATE_FLAGS, argv).items():
        with contextlib.suppress(ValueError):  # LeRobot's own parser reports a malformed value
            found[flag] = float(value)
    return found


def require_control_rate(
    embodiment: Embodiment, fps: float, where: str, flag: str, what: str = "the policy"
) -> None:
    """Raise :class:`EmbodimentMismatchError` when ``fps`` (given as ``where``) is not the embodiment's rate."""
    hz = embodiment.control_hz
    if abs(fps - hz) > 1e-9:
        raise EmbodimentMismatchError(
            f"{where} is {fps:g} fps, but {what} acts for the {embodiment.name} embodiment, whose control "
            f"rate is {hz} Hz (the rate its policies were trained at): run with {flag}={hz}"
        )


def check_control_rate(
    embodiment: Embodiment,
    *,
    argv: list[str] | None = None,
    dataset_root: str | Path | None = None,
    what: str = "the policy",
) -> None:
    """Raise :class:`EmbodimentMismatchError` when LeRobot runs at a rate other than the embodiment's."""
    rates = rates_from_argv(argv)
    if dataset_root is not None:
        info = Path(dataset_root) / "meta" / "info.json"
        if info.is_file():
            fps = json.loads(info.read_text()).get("fps")
            if fps is not None:
                rates[f"the dataset at {dataset_root}"] = float(fps)
    for where, fps in rates.items():
        require_control_rate(embodiment, fps, where, "--fps" if where == "--fps" else "--dataset.fps", what)
