from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.robots.config import RobotConfig


@RobotConfig.register_subclass("flowcontrol_panda_sim")
@dataclass(kw_only=True)
class FlowControlPandaSimConfig(RobotConfig):
    """``--robot.type=flowcontrol_panda_sim``: the MuJoCo Panda as a LeRobot robot (no hardware).

    A fresh trial (scene reset, seed ``seed + trial``) starts at ``connect`` and at the start of
    every ``lerobot-record`` episode (read from its "Recording episode N" log line; see
    ``lerobot_flowcontrol.teleop.record_phases.RecordPhases``). Under other loops (``lerobot-rollout``), set
    ``hold_after_end_s`` to start a new trial that long after the previous one ended.
    """

    task: str = "two_block"
    image_size: int = 224
    camera_names: list[str] = field(default_factory=lambda: ["scene", "wrist"])
    gap_cm: int = 4
    action_mode: str = "joint_velocity"
    seed: int = 0
    hold_after_end_s: float | None = None
