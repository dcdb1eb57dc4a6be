"""The SO-101 arm as LeRobot's ``so101_follower`` drives it.

LeRobot's ``so_follower`` with ``use_degrees=True`` (its default) reports and takes the five body
joints in degrees and the gripper in 0-100, where the position increases as the gripper closes
(0 open, 100 closed; LeRobot's ``GripperVelocityToJoint`` notes the same sign). The kinematics are
example-robot-data's ``so101.urdf`` (end effector ``gripper_frame_link``). As LeRobot's own
``RobotKinematics`` does, the calibrated zero is taken as the URDF's zero; a robot calibrated
otherwise sets ``zero_offsets``. A 5-DoF arm cannot follow a full 6-D twist, so the IK weighs
position 1 and orientation 0.01 (LeRobot's weights) and pulls no joint toward a home posture.
"""

from __future__ import annotations

from .embodiment import JOINT_POSITION, Embodiment
from .kinematics import IKConfig
from .urdf import URDFDescription

SO_ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll")

SO101 = Embodiment(
    name="so101",
    joints=SO_ARM_JOINTS,
    urdf_joints=SO_ARM_JOINTS,
    urdf=URDFDescription("so_arm_description", "urdf/so101.urdf"),
    ee_frame="gripper_frame_link",
    home=(0.0, 0.0, 0.0, 0.0, 0.0),
    # LeRobot's default rate for the arm (lerobot-record / lerobot-rollout at 30 fps).
    control_hz=30,
    joint_unit="deg",
    gripper_range=(0.0, 100.0),
    action_spaces=(JOINT_POSITION,),
    robot_types=("so101_follower", "flowcontrol_so101_sim"),
    robot_config=(("use_degrees", True),),
    # A 30 cm arm: a fifth of the Panda's reach, half its key speed.
    key_speed=0.05,
    ik=IKConfig(orientation_weight=0.01, nullspace_gain=0.0),
    workspace_center=(0.2, 0.0, 0.05),
)
