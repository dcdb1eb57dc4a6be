from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.robots.config import RobotConfig


@RobotConfig.register_subclass("flowcontrol_so101_sim")
@dataclass(kw_only=True)
class FlowControlSO101SimConfig(RobotConfig):
    """``--robot.type=flowcontrol_so101_sim``: the MuJoCo SO-101 as a LeRobot robot (no hardware).

    Its joint features are those of LeRobot's ``so101_follower`` (read from the real class, built
    but never connected), in the same units: degrees for the five body joints (``use_degrees``,
    which must stay true: the simulation speaks degrees), 0-100 for the gripper (0 open). A
    dataset recorded with it has the real arm's schema, plus the ``front`` / ``wrist`` cameras.
    ``max_relative_target`` caps each step's target change as on the real arm (degrees; a number
    for all joints or a ``{"<motor>": cap}`` dict). Trials follow ``lerobot-record``'s episodes as
    ``flowcontrol_panda_sim``'s do; under other loops, ``hold_after_end_s`` after one ended.
    """

    task: str = "two_block"
    image_size: int = 224
    camera_names: list[str] = field(default_factory=lambda: ["front", "wrist"])
    seed: int = 0
    hold_after_end_s: float | None = None
    use_degrees: bool = True
    max_relative_target: float | dict[str, float] | None = None
