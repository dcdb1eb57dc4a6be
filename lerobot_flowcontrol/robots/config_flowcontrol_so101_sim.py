from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.robots.config import RobotConfig

from lerobot_flowcontrol.core.errors import InvalidInputError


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
    target: str = "any"  # two_block: which placed block is the trial's success (any, left, right)
    hold_after_end_s: float | None = None
    use_degrees: bool = True
    max_relative_target: float | dict[str, float] | None = None

    def __post_init__(self):
        from lerobot_flowcontrol.embodiment import SO101
        from lerobot_flowcontrol.sim import SO101_TASKS
        from lerobot_flowcontrol.sim.robots import task_for_target
        from lerobot_flowcontrol.sim.robots.so101 import CAMERAS

        super().__post_init__()
        SO101.check_robot_config(self.type, self)
        if self.task not in SO101_TASKS:
            raise InvalidInputError(
                f"--robot.task must be one of {', '.join(SO101_TASKS)}; got {self.task!r}"
            )
        task_for_target(self.task, 4, "so101", self.target, flag="--robot.target")
        bad = [c for c in self.camera_names if c not in CAMERAS]
        if bad:
            raise InvalidInputError(f"--robot.camera_names: unknown {bad}; available {list(CAMERAS)}")
        cap = self.max_relative_target
        motors = {n.removesuffix(".pos") for n in SO101.state_names}
        if isinstance(cap, int | float) and not isinstance(cap, bool):
            self.max_relative_target = float(cap)  # LeRobot's clip takes a float or a dict, not an int
        elif isinstance(cap, dict) and set(cap) != motors:
            raise InvalidInputError(
                f"--robot.max_relative_target as a dict needs exactly the motors {sorted(motors)}; got {sorted(cap)}"
            )
