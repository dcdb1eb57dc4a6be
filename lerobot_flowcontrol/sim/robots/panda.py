"""The simulated DROID-like Franka Panda: its MuJoCo model, control, expert motion and env.

One URDF (the embodiment's, from example-robot-data's ``panda_description``) serves MuJoCo and
Pinocchio, so their kinematics agree by construction. MuJoCo gets position servos (Menagerie
gains), armature and gravity compensation on top of the URDF, because the URDF has no actuators
and its tiny link inertias make plain servos unstable.
"""

from __future__ import annotations

import numpy as np

from lerobot_flowcontrol.embodiment import EE_DELTA, PANDA as EMBODIMENT
from lerobot_flowcontrol.embodiment.kinematics import rot_z, rotation_error

from ..experts import ExecutionNoise, ExpertConfig, PickPlace, SidewaysPush
from ..mujoco_gl import mujoco
from ..scene import COLORS, Table
from ..tabletop import TabletopEnv
from ..tasks import TASKS
from .base import SimRobot

ARM_JOINTS = EMBODIMENT.urdf_joints
HOME_Q = np.asarray(EMBODIMENT.home, dtype=float)
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
FINGER_OPEN = 0.04  # metres per finger
KP = np.array([4500, 4500, 3500, 3500, 2000, 2000, 2000], dtype=float)
CAMERAS = ("scene", "wrist")
MAX_JOINT_VEL = 1.0
MAX_EE_SPEED = 0.5  # m/s
MAX_EE_ANGULAR_SPEED = 1.5  # rad/s
RESYNC_RAD = 0.2
#: ``ee_delta`` demos: TCP-velocity noise (m/s) per rad/s of joint noise, about the Panda's reach.
EE_NOISE_PER_JOINT_NOISE = 0.5


def _robot_spec() -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_string(EMBODIMENT.urdf.text())
    spec.compiler.fusestatic = False  # keep panda_hand_tcp, the frame Pinocchio uses
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.noslip_iterations = 2
    for body in spec.bodies:
        if body.name.startswith("panda_"):
            body.gravcomp = 1.0
    for geom in spec.geoms:
        geom.rgba = COLORS["white"]
        geom.condim = 4
        geom.friction = (1.0, 0.01, 0.001)
    for name in ("panda_leftfinger", "panda_rightfinger", "panda_hand"):
        for geom in spec.body(name).geoms:
            geom.rgba = COLORS["dark"]
            geom.friction = (1.5, 0.02, 0.002)
            geom.condim = 6
            geom.solref = (0.01, 1)
    for i, jname in enumerate(ARM_JOINTS):
        j = spec.joint(jname)
        j.armature = 0.1
        j.damping = (1.0, 0.0, 0.0)
        act = spec.add_actuator(name=f"act_{jname}", target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=float(KP[i]), kv=float(KP[i]) / 10)
        act.ctrlrange = j.range
        act.ctrllimited = True
    for jname in FINGER_JOINTS:
        j = spec.joint(jname)
        j.armature = 0.01
        j.damping = (2.0, 0.0, 0.0)
    act = spec.add_actuator(name="act_gripper", target=FINGER_JOINTS[0], trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=300.0, kv=20.0)
    act.ctrlrange = (0.0, FINGER_OPEN)
    act.ctrllimited = True
    act.forcerange = (-40.0, 40.0)
    act.forcelimited = True
    # Pinch-grasp contact point and a frame for the wrist camera.
    tcp = spec.body("panda_hand_tcp")
    tcp.add_site(name="tcp", pos=(0, 0, 0), size=(0.004, 0, 0), rgba=(0, 0, 0, 0))
    hand = spec.body("panda_hand")
    # Looks along the hand's +z (toward the fingertips), mounted behind and above the fingers;
    # MuJoCo cameras look along their -z, and a half turn about x makes them look along +z.
    hand.add_camera(name="wrist", pos=(0.06, 0.0, 0.03), quat=(0.0, 1.0, 0.0, 0.0), fovy=80)
    return spec


class PandaArm(SimRobot):
    name = "panda"
    embodiment = EMBODIMENT
    label = "Panda"
    dataset_robot_type = "franka_panda_sim"
    # DROID's external camera sits to the side of the robot, looking at the workspace.
    table = Table(
        half_size=(0.45, 0.6, 0.02),
        center_x=0.4,
        light_pos=(0.6, 0.0, 1.6),
        camera="scene",
        camera_pos=(0.95, -0.42, 0.42),
        camera_target=(0.48, 0.0, 0.02),
        camera_fovy=45,
        spawn_y=(-0.5, 0.1),
    )
    cameras = CAMERAS
    tcp_site = "tcp"
    start_q = tuple(HOME_Q)
    substeps = 33
    reset_settle_steps = 60
    reach_height = 0.06
    reach_radius = 0.035
    expert_config_class = ExpertConfig
    pick_place = PickPlace()  # its defaults are the Panda's
    expert_settle_steps = 15
    task_names = TASKS
    key_release_margin = 0.05

    def robot_spec(self):
        return _robot_spec()

    def bind(self, env) -> None:
        m = env.model
        env._arm_qadr = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        env._arm_dadr = np.array([m.joint(j).dofadr[0] for j in ARM_JOINTS])
        env._finger_qadr = np.array([m.joint(j).qposadr[0] for j in FINGER_JOINTS])
        env._arm_act = np.array([m.actuator(f"act_{j}").id for j in ARM_JOINTS])
        env._grip_act = m.actuator("act_gripper").id
        env.q_low, env.q_high = m.jnt_range[[m.joint(j).id for j in ARM_JOINTS]].T.copy()
        env._ik = EMBODIMENT.kinematics() if env.action_mode == EE_DELTA else None

    def action_bounds(self, env):
        n = EMBODIMENT.n_joints
        if env.action_mode == "joint_velocity":
            return np.r_[-MAX_JOINT_VEL * np.ones(n), 0.0], np.r_[MAX_JOINT_VEL * np.ones(n), 1.0]
        if env.action_mode == EE_DELTA:
            lim = np.r_[np.full(3, MAX_EE_SPEED), np.full(3, MAX_EE_ANGULAR_SPEED)] / env.control_hz
            return np.r_[-lim, 0.0], np.r_[lim, 1.0]
        return np.r_[env.q_low, 0.0], np.r_[env.q_high, 1.0]

    def gripper_reading(self, env) -> float:
        """Measured closure in [0, 1] (1 = closed)."""
        return float(np.clip(1 - env.data.qpos[env._finger_qadr[0]] / FINGER_OPEN, 0, 1))

    def hold_posture(self, env, q0) -> None:
        env.data.qpos[env._arm_qadr] = q0
        env.data.qpos[env._finger_qadr] = FINGER_OPEN
        env.q_cmd = q0.copy()
        env.data.ctrl[env._arm_act] = q0
        env.data.ctrl[env._grip_act] = FINGER_OPEN

    def ee_delta_joint_velocities(self, env, delta: np.ndarray) -> np.ndarray:
        """The joint velocities (rad/s) that move the commanded TCP by ``delta`` (m, axis-angle rad)
        over one control period: the twist ``delta * rate``, clipped, through the IK at ``q_cmd``."""
        twist = np.asarray(delta, dtype=float) * env.control_hz
        for part, cap in ((slice(0, 3), MAX_EE_SPEED), (slice(3, 6), MAX_EE_ANGULAR_SPEED)):
            n = np.linalg.norm(twist[part])
            if n > cap:
                twist[part] *= cap / n
        return env._ik.joint_velocities(env.q_cmd, twist)

    def command(self, env, action) -> None:
        n, layout = EMBODIMENT.n_joints, env.action_layout
        if env.action_mode in ("joint_velocity", EE_DELTA):
            if env.action_mode == EE_DELTA:
                qdot = self.ee_delta_joint_velocities(env, action[: len(layout.arm_dims)])
            else:
                qdot = np.clip(action[:n], -MAX_JOINT_VEL, MAX_JOINT_VEL)
            # The servo target integrates the velocities; re-synchronised to the measured joints
            # when it leads them by more than RESYNC_RAD (e.g. after contact).
            if np.abs(env.q_cmd - env.q).max() > RESYNC_RAD:
                env.q_cmd = env.q
            env.q_cmd = np.clip(env.q_cmd + qdot * (1.0 / env.control_hz), env.q_low, env.q_high)
        else:
            env.q_cmd = np.clip(action[:n], env.q_low, env.q_high)
        g = float(np.clip(action[layout.gripper_dim], 0.0, 1.0))
        env.data.ctrl[env._arm_act] = env.q_cmd
        env.data.ctrl[env._grip_act] = FINGER_OPEN * (1.0 - g)

    # -- the scripted expert: a Cartesian twist through damped least squares ----------------------
    def expert_kinematics(self):
        return EMBODIMENT.kinematics()

    def grasp_frame(self, kin, env) -> np.ndarray:
        # At DROID's home the fingers close along the world's (1, -1) diagonal.
        _, rot_home = kin.fk(env.q_cmd if env.q_cmd is not None else env.q)
        return rot_z(-np.pi / 4) @ rot_home

    def expert_command(self, env, kin, q, pose, v, rot_des, gripper):
        w = 3.0 * rotation_error(pose[1], rot_des)
        wn = np.linalg.norm(w)
        if wn > 1.2:
            w *= 1.2 / wn
        twist = np.r_[v, w]
        if env.action_mode == EE_DELTA:
            return np.r_[twist / env.control_hz, gripper].astype(np.float32)
        return np.r_[kin.joint_velocities(q, twist), gripper].astype(np.float32)

    def expert_hold(self, env, gripper):
        return np.r_[np.zeros(len(env.action_layout.arm_dims)), gripper]

    def execution_noise(self, env, scale, rng):
        if env.action_mode == EE_DELTA:
            return ExecutionNoise(
                n_joints=3, hz=env.control_hz, scale=scale * EE_NOISE_PER_JOINT_NOISE, rng=rng
            )
        return super().execution_noise(env, scale, rng)

    def sideways_push(self, prob, rng, kin, config):
        # 0.27-1 s long, by default starting in the first 1.7 s: while the block choice is made.
        return SidewaysPush(
            kin=kin, prob=prob, start=config.push_start_steps(EMBODIMENT.control_hz, (0, 25)), rng=rng
        )

    def perturbed(self, env, action, noise, push, step):
        ee = env.action_mode == EE_DELTA
        out = action
        if noise is not None:
            out = np.array(out, dtype=np.float32, copy=True)
            out[: len(noise)] += noise / env.control_hz if ee else noise
        if push is not None and push.active(step):
            out = np.array(out, dtype=np.float32, copy=True)
            if ee:
                out[1] += push.window[2] / env.control_hz
            else:
                out[: EMBODIMENT.n_joints] += push.joint_velocity(env.q_cmd, step)
        return out


PANDA = PandaArm()


class FlowControlPandaEnv(TabletopEnv):
    """A DROID-like Franka Panda in MuJoCo with the paper's four tasks.

    Control at the Panda embodiment's rate (DROID's). Action (8-D, DROID convention): 7 joint
    velocities in rad/s (clipped to [-1, 1] as DROID does) + gripper position in [0, 1] (0 open,
    1 closed). With ``action_mode="joint_position"`` the first 7 entries are absolute joint targets
    instead. With ``action_mode="ee_delta"`` the action is 7-D, LIBERO's layout: the TCP's position
    change (m) and rotation change (axis-angle, rad) over one control period, in the robot's base
    frame, + the gripper; the env turns it into joint velocities with its own differential IK (the
    embodiment's damped least squares, with its null-space pull and joint limits: the scripted
    expert's IK, so an expert's twist gives the same motion in every mode), clipped to 0.5 m/s and
    1.5 rad/s. Joint velocities are integrated into the servo *target* (``q_cmd += qdot * dt``),
    which is re-synchronised to the measured joints when they lag by more than 0.2 rad (e.g. after
    contact).

    Observation (gymnasium Dict, LeRobot's env convention): ``pixels`` = {``scene``, ``wrist``}
    uint8 HWC images; ``agent_pos`` = 7 joints + gripper (``observation.state``);
    ``environment_state`` = object poses (pos xyz + quat wxyz each, in the task's object order)
    followed by the fixtures' xy.

    ``info``: ``is_success``, ``failed``, ``reached`` (the object the TCP first went down to: below
    6 cm within 3.5 cm of its centre), ``task`` and the task's own (``placed``, ...).
    ``task``: two_block, five_block (``gap_cm`` 0, 2 or 4), marker_bowl, cup_stack. ``target``
    (``two_block``): ``any``, ``left`` or ``right``, which placed block counts as success.
    ``publish_to_bus``: publish each observation for a simulated operator (see :class:`TabletopEnv`).
    ``video_size`` (with ``obs_images=False``): the scene camera at that size as ``pixels["video"]``,
    the frame ``lerobot-eval`` makes its videos of; 0 (the default) for none.
    """

    arm = PANDA


PandaArm.env_class = FlowControlPandaEnv
