from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.robots.config import RobotConfig

from lerobot_flowcontrol.core.errors import InvalidInputError


@RobotConfig.register_subclass("flowcontrol_panda_sim")
@dataclass(kw_only=True)
class FlowControlPandaSimConfig(RobotConfig):
    """``--robot.type=flowcontrol_panda_sim``: the MuJoCo Panda as a LeRobot robot (no hardware).

    A fresh trial (scene reset, seed ``seed + trial``) starts at ``connect`` and at the start of
    every ``lerobot-record`` episode (read from its "Recording episode N" log line; see
    ``lerobot_flowcontrol.teleop.record_phases.RecordPhases``). Under other loops (``lerobot-rollout``), set
    ``hold_after_end_s`` to start a new trial that long after the previous one ended.
    ``action_mode``: the policy's action space, ``joint_velocity`` (default), ``joint_position`` or
    ``ee_delta`` (refused at parse when unknown). ``target`` (two_block): ``any``, ``left`` or
    ``right``, which placed block counts as the trial's success, as ``--env.target`` does for
    ``lerobot-eval``: the success label of a recording steered toward one block.
    """

    task: str = "two_block"
    image_size: int = 224
    camera_names: list[str] = field(default_factory=lambda: ["scene", "wrist"])
    gap_cm: int = 4
    action_mode: str = "joint_velocity"
    seed: int = 0
    target: str = "any"
    hold_after_end_s: float | None = None

    def __post_init__(self):
        from lerobot_flowcontrol.embodiment import PANDA
        from lerobot_flowcontrol.sim.robots import task_for_target

        super().__post_init__()
        if self.action_mode not in PANDA.action_spaces:
            raise InvalidInputError(
                f"--robot.action_mode must be one of {list(PANDA.action_spaces)}; got {self.action_mode!r}"
            )
        task_for_target(self.task, self.gap_cm, "panda", self.target, flag="--robot.target")
