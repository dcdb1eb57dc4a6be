"""The simulated SO-101 arm: its MuJoCo model (servos, jaw pads, a grasp point, a wrist camera),
its control in ``so101_follower``'s units, its expert motion and its env.

One URDF (the SO-101 embodiment's, example-robot-data's ``so101.urdf``) serves MuJoCo and
Pinocchio, so their kinematics agree by construction. On top of it: position servos on the six
joints, gravity compensation, and box pads on the two jaws. The URDF's meshes stay for the
cameras but do not collide: MuJoCo collides meshes as convex hulls, and the hull of the fixed
jaw's link fills the space between the jaws, so a block could never sit between them.

A ``grasp`` frame is added to the URDF (for MuJoCo and Pinocchio alike) midway between the pads,
near their tips: the point the scripted expert places on an object. ``gripper_frame_link``, the
frame LeRobot's kinematics and the keyboard use, sits at the fixed jaw's tip.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from lerobot_flowcontrol.core.errors import InvalidInputError
from lerobot_flowcontrol.embodiment import SO101 as EMBODIMENT

from .. import SO101_TASKS
from ..experts import ExpertConfig, PickPlace, SidewaysPush
from ..mujoco_gl import mujoco
from ..scene import COLORS, Table
from ..tabletop import TabletopEnv
from ..tasks import TwoBlock
from .base import SimRobot

SO101 = EMBODIMENT
ARM_JOINTS = SO101.urdf_joints
JAW_JOINT = "gripper"
HOME_Q = np.asarray(SO101.home, dtype=float)
# The jaw angle (URDF, rad) at the embodiment's gripper values: 0 (open) and 100 (closed), the
# URDF's joint range, so the simulated 0-100 spans what a calibrated arm's does.
JAW_OPEN = 1.74533
JAW_CLOSED = -0.174533
# The grasp point in gripper_frame_link (its +z points out of the jaws, +x from the moving jaw
# to the fixed one): between the pads, 8 mm in from their tips.
GRASP_OFFSET = (-0.008, 0.0, -0.008)
GRASP_FRAME = "grasp"
# Pads: half sizes and centres in gripper_frame_link, at jaw angle 0 for the moving one.
PAD_HALF = (0.004, 0.009, 0.018)
FIXED_PAD_CENTER = (0.008, 0.0, -0.018)
MOVING_PAD_CENTER = (-0.024, 0.0, -0.018)
KP = np.array([40.0, 40.0, 30.0, 15.0, 8.0, 6.0])


def gripper_to_jaw(g: float | np.ndarray) -> np.ndarray:
    """so101_follower gripper value (0 open - 100 closed) -> URDF jaw angle (rad)."""
    g = np.clip(np.asarray(g, dtype=float), 0.0, 100.0)
    return JAW_OPEN + (JAW_CLOSED - JAW_OPEN) * g / 100.0


def jaw_to_gripper(angle: float | np.ndarray) -> np.ndarray:
    return np.clip((np.asarray(angle, dtype=float) - JAW_OPEN) / (JAW_CLOSED - JAW_OPEN) * 100.0, 0.0, 100.0)


@functools.cache
def urdf_text() -> str:
    """The SO-101 URDF with the ``grasp`` frame fixed to ``gripper_frame_link``."""
    text = SO101.urdf.text()
    x, y, z = GRASP_OFFSET
    extra = (
        f'  <link name="{GRASP_FRAME}"/>\n'
        f'  <joint name="{GRASP_FRAME}_joint" type="fixed">\n'
        f'    <parent link="gripper_frame_link"/>\n    <child link="{GRASP_FRAME}"/>\n'
        f'    <origin xyz="{x} {y} {z}" rpy="0 0 0"/>\n  </joint>\n'
    )
    head, tail = text.rsplit("</robot>", 1)
    return head + extra + "</robot>" + tail


def grasp_kinematics(orientation_weight: float = 0.3):
    """Pinocchio kinematics of the grasp point (the expert's frame)."""
    from lerobot_flowcontrol.embodiment.kinematics import IKConfig, Kinematics

    config = IKConfig(
        damping=0.02,
        nullspace_gain=0.0,
        limit_margin=0.05,
        max_joint_velocity=3.0,
        orientation_weight=orientation_weight,
    )
    return Kinematics(urdf_text(), ARM_JOINTS, GRASP_FRAME, home=HOME_Q, config=config)


def _pad_pose_in_jaw(spec_model, center) -> tuple[np.ndarray, np.ndarray]:
    """A pad centre given in gripper_frame_link at jaw angle 0, in the moving jaw's body frame."""
    data = mujoco.MjData(spec_model)
    mujoco.mj_forward(spec_model, data)
    gf, jaw = spec_model.body("gripper_frame_link").id, spec_model.body(MOVING_JAW_BODY).id
    world = data.xpos[gf] + data.xmat[gf].reshape(3, 3) @ np.asarray(center)
    rot_jaw = data.xmat[jaw].reshape(3, 3)
    pos = rot_jaw.T @ (world - data.xpos[jaw])
    rot = rot_jaw.T @ data.xmat[gf].reshape(3, 3)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    return pos, quat


MOVING_JAW_BODY = "moving_jaw_so101_v1_link"
# The URDF's meshes have 320 k triangles (the Panda's 2 k): drawn as they are, two 224 px cameras
# run below real time on a CPU renderer. Vertex clustering on this grid (m) keeps the arm's look.
MESH_CELL = 0.003


def read_stl(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and triangles (m, 3) of a binary STL file, duplicate vertices merged."""
    raw = np.fromfile(path, dtype=np.uint8)
    n = int(np.frombuffer(raw[80:84].tobytes(), dtype="<u4")[0])
    if raw.size != 84 + 50 * n:
        raise InvalidInputError(
            f"{path} is not a binary STL file (the SO-101 meshes of example-robot-data are)"
        )
    rec = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    tris = np.frombuffer(raw[84:].tobytes(), dtype=rec, count=n)["v"].reshape(-1, 3).astype(float)
    verts, inverse = np.unique(tris, axis=0, return_inverse=True)
    return verts, inverse.reshape(-1, 3)


def decimate(verts: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: vertices in one grid cell become their mean; collapsed triangles go."""
    keys = np.floor(verts / cell).astype(np.int64)
    _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.reshape(-1)
    merged = np.zeros((counts.size, 3))
    np.add.at(merged, cluster, verts)
    merged /= counts[:, None]
    tri = cluster[faces]
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
    _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)  # one of each duplicate
    return merged, tri[np.sort(first)]


def _lighten_meshes(spec) -> None:
    for mesh in spec.meshes:
        verts, faces = decimate(*read_stl(mesh.file), MESH_CELL)
        mesh.file = ""
        mesh.uservert = verts.reshape(-1).tolist()
        mesh.userface = faces.reshape(-1).tolist()


def robot_spec(colors: dict):
    """The SO-101 as a MuJoCo spec: servos, pads, the grasp site and the wrist camera."""
    text = urdf_text()
    spec = mujoco.MjSpec.from_string(text)
    spec.compiler.fusestatic = False  # keep gripper_frame_link and grasp, the frames Pinocchio uses
    spec.compiler.discardvisual = False  # the non-colliding meshes below are still drawn
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.noslip_iterations = 2
    # Pad poses need the compiled kinematics of the bare URDF at qpos 0.
    bare = mujoco.MjSpec.from_string(text)
    bare.compiler.fusestatic = False
    jaw_pos, jaw_quat = _pad_pose_in_jaw(bare.compile(), MOVING_PAD_CENTER)
    _lighten_meshes(spec)
    for body in spec.bodies:
        if body.name and body.name != "world":
            body.gravcomp = 1.0
    for geom in spec.geoms:
        geom.contype = 0
        geom.conaffinity = 0
        geom.rgba = colors["so101"]
    for jname, kp in zip((*ARM_JOINTS, JAW_JOINT), KP, strict=True):
        j = spec.joint(jname)
        j.armature = 0.01
        j.damping = (0.1, 0.0, 0.0)
        act = spec.add_actuator(name=f"act_{jname}", target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=float(kp), kv=float(kp) / 20)
        act.ctrlrange = j.range
        act.ctrllimited = True
        act.forcerange = (-3.0, 3.0) if jname != JAW_JOINT else (-1.0, 1.0)
        act.forcelimited = True
    pad = {
        "type": mujoco.mjtGeom.mjGEOM_BOX,
        "size": PAD_HALF,
        "rgba": colors["dark"],
        "condim": 6,
        "friction": (1.5, 0.02, 0.002),
        "solref": (0.01, 1),
        "mass": 0.002,
    }
    spec.body("gripper_frame_link").add_geom(name="fixed_pad", pos=FIXED_PAD_CENTER, **pad)
    spec.body(MOVING_JAW_BODY).add_geom(name="moving_pad", pos=jaw_pos, quat=jaw_quat, **pad)
    spec.body(GRASP_FRAME).add_site(name="grasp", pos=(0, 0, 0), size=(0.003, 0, 0), rgba=(0, 0, 0, 0))
    # Looks out of the jaws (the frame's +z) from behind and above the fixed jaw.
    spec.body("gripper_frame_link").add_camera(
        name="wrist", pos=(0.03, 0.0, -0.07), quat=(0.0, 1.0, 0.0, 0.0), fovy=85
    )
    return spec


CAMERAS = ("front", "wrist")
# The start posture (degrees): jaws down, 11 cm over the workspace's centre, open.
START_Q_DEG = (0.0, -30.0, 30.0, 90.0, 0.0)
START_GRIPPER = 40.0
GRIPPER_CLOSED = 100.0
# The jaws pointing down, closing along world x: the grasp frame's z down, its x backward.
R_DOWN = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass
class SO101ExpertConfig(ExpertConfig):
    """:class:`~lerobot_flowcontrol.sim.experts.ExpertConfig` at the SO-101's scale (a 30 cm arm)."""

    speed: tuple[float, float] = (0.08, 0.13)
    approach_height: tuple[float, float] = (0.05, 0.07)
    via_offset: float = 0.02
    grasp_jitter: float = 0.002

    # ExpertConfig's options that only the Panda's expert acts on, each with why the SO-101's does
    # not; set on this config, they are refused rather than silently ignored.
    PANDA_ONLY = {
        "careful_grasp": "its two_block grasp has no slow descent",
        "approach_jitter": "it plans its own approach",
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, why in self.PANDA_ONLY.items():
            if getattr(self, name):
                flag = "--" + name.replace("_", "-")
                raise InvalidInputError(
                    f"{name} is the Panda expert's; the SO-101 expert ignores it ({why}): "
                    f"leave {flag} out for --robot so101"
                )


class SO101TwoBlock(TwoBlock):
    """two_block within a 30 cm arm's top-down reach: hole at (0.20, 0) +- 1 cm, blocks 8 cm
    left/right of it, +- 1 cm each, yaw +- 10 deg, on a 50 x 60 cm table."""

    hole_x = 0.20
    block_dy = 0.08


class SO101Arm(SimRobot):
    name = "so101"
    embodiment = EMBODIMENT
    label = "SO-101"
    dataset_robot_type = "so101_sim"
    # The usual SO-101 set-up: a camera in front of the arm, facing it, above the workspace.
    table = Table(
        camera="front",
        camera_fovy=55,
        camera_pos=(0.46, 0.0, 0.30),
        camera_target=(0.17, 0.0, 0.0),
        light_pos=(0.3, 0.0, 1.2),
        center_x=0.20,
        half_size=(0.25, 0.30, 0.02),
        spawn_y=(-0.25, 0.05),
    )
    cameras = CAMERAS
    tcp_site = GRASP_FRAME
    start_q = START_Q_DEG
    substeps = 17
    reset_settle_steps = 40
    reach_height = 0.04
    reach_radius = 0.025
    expert_config_class = SO101ExpertConfig
    pick_place = PickPlace(
        gripper_open=START_GRIPPER,
        gripper_closed=GRIPPER_CLOSED,
        open_below=START_GRIPPER + 15,
        grasp_above=0.002,
        place_above=(0.004, 0.008),
        over_target_rise=0.03,
        lift_z=0.08,
        retreat_z=0.10,
        tol_approach=0.008,
        tol_descend=0.003,
        tol_lift=0.01,
        tol_transit=0.02,
        tol_over=0.004,
        tol_lower=0.003,
        careful_tols=(0.004, 0.003),
        careful_lower_speed=0.05,
        grasp_hold=12,
        release_hold=10,
        tol_retreat=0.015,
        keep_block_yaw=False,
        dropped_z=0.025,
    )
    expert_settle_steps = EMBODIMENT.control_hz  # one second
    task_classes = {"two_block": SO101TwoBlock}
    task_names = SO101_TASKS
    key_release_margin = 0.02
    operator_scale = 0.5

    def robot_spec(self):
        return robot_spec({**COLORS, "so101": (0.93, 0.9, 0.82, 1)})

    def bind(self, env) -> None:
        m = env.model
        env._arm_qadr = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        env._jaw_qadr = m.joint(JAW_JOINT).qposadr[0]
        env._arm_act = np.array([m.actuator(f"act_{j}").id for j in ARM_JOINTS])
        env._jaw_act = m.actuator(f"act_{JAW_JOINT}").id
        low, high = m.jnt_range[[m.joint(j).id for j in ARM_JOINTS]].T
        env.q_low, env.q_high = np.rad2deg(low), np.rad2deg(high)

    def action_bounds(self, env):
        lo_g, hi_g = EMBODIMENT.gripper_range
        return np.r_[env.q_low, lo_g], np.r_[env.q_high, hi_g]

    def gripper_reading(self, env) -> float:
        """Measured gripper, 0 (open) - 100 (closed)."""
        return float(jaw_to_gripper(env.data.qpos[env._jaw_qadr]))

    def start_posture(self, env, options):
        if options and "q0" in options:
            q0 = np.asarray(options["q0"], dtype=float).reshape(-1)
            n = EMBODIMENT.n_joints
            if q0.shape != (n,) or not np.isfinite(q0).all():
                raise InvalidInputError(f"options['q0'] must be {n} finite joint angles in degrees, got {q0}")
            return np.clip(q0, env.q_low, env.q_high)
        return np.asarray(START_Q_DEG, dtype=float)

    def hold_posture(self, env, q0) -> None:
        jaw = float(gripper_to_jaw(START_GRIPPER))
        env.data.qpos[env._arm_qadr] = EMBODIMENT.joints_to_rad(q0)
        env.data.qpos[env._jaw_qadr] = jaw
        env.q_cmd = q0.copy()
        env.data.ctrl[env._arm_act] = EMBODIMENT.joints_to_rad(q0)
        env.data.ctrl[env._jaw_act] = jaw

    def command(self, env, action) -> None:
        n = EMBODIMENT.n_joints
        env.q_cmd = np.clip(action[:n], env.q_low, env.q_high)
        env.data.ctrl[env._arm_act] = EMBODIMENT.joints_to_rad(env.q_cmd)
        env.data.ctrl[env._jaw_act] = float(gripper_to_jaw(action[n]))

    # -- the scripted expert: position IK on the grasp point ----------------------------------------
    def expert_kinematics(self):
        return grasp_kinematics()

    def grasp_frame(self, kin, env) -> np.ndarray:
        return R_DOWN

    def expert_command(self, env, kin, q, pose, v, rot_des, gripper):
        """Joint targets (degrees) that put the grasp point one control period along ``v``."""
        q_next = kin.inverse(q, pose[0] + v / env.control_hz, rot_des)
        return np.r_[EMBODIMENT.joints_from_rad(q_next), gripper].astype(np.float32)

    def expert_hold(self, env, gripper):
        return np.r_[env.q_cmd, gripper].astype(np.float32)

    def sideways_push(self, prob, rng, kin, config):
        hz = EMBODIMENT.control_hz
        # 0.33-1 s long, by default starting in the first half second: while the block choice is made.
        start = config.push_start_steps(hz, (0, hz // 2))
        return SidewaysPush(
            kin=kin, prob=prob, speed=(0.06, 0.14), duration=(hz // 3, hz), start=start, rng=rng
        )

    def perturbed(self, env, action, noise, push, step):
        """Joint velocities (noise, push) integrated over a control period into the joint targets."""
        n, hz = EMBODIMENT.n_joints, env.control_hz
        out = np.array(action, dtype=np.float64)
        if noise is not None:
            out[:n] += EMBODIMENT.rates_from_rad(noise) / hz
        if push is not None:
            qdot = push.joint_velocity(EMBODIMENT.joints_to_rad(env.q_cmd), step)
            if qdot is not None:
                out[:n] += EMBODIMENT.rates_from_rad(qdot) / hz
        return out


SO101_ARM = SO101Arm()


class FlowControlSO101Env(TabletopEnv):
    """A simulated SO-101 arm in MuJoCo, in ``so101_follower``'s units.

    Control at the SO-101 embodiment's rate (30 fps, LeRobot's default for the arm). Action (6-D,
    what ``so101_follower`` takes): absolute joint targets of ``shoulder_pan, shoulder_lift,
    elbow_flex, wrist_flex, wrist_roll`` in degrees (clipped to the URDF's limits) and the gripper in
    0-100 (0 open, 100 closed), held by position servos. The calibrated zero is the URDF's zero.

    Observation (gymnasium Dict, LeRobot's env convention): ``pixels`` = {``front``, ``wrist``}
    uint8 HWC images; ``agent_pos`` = the five joints (degrees) and the measured gripper (0-100), the
    ``observation.state`` of a recording of the real arm; ``environment_state`` = object poses (pos
    xyz + quat wxyz each, in the task's object order) followed by the fixtures' xy.

    ``info``: ``is_success``, ``failed``, ``placed`` (``left`` / ``right`` / ``""``), ``reached`` (the
    block the grasp point first went down to: below 4 cm within 2.5 cm of its centre), ``task``.
    Task: ``two_block`` (:class:`SO101TwoBlock`); ``target`` (``any``, ``left``, ``right``) which
    placed block counts as success. ``publish_to_bus``: publish each observation for a simulated
    operator (see :class:`~lerobot_flowcontrol.sim.tabletop.TabletopEnv`). ``video_size`` (with
    ``obs_images=False``): the front camera at that size as ``pixels["video"]``, the frame
    ``lerobot-eval`` makes its videos of; 0 (the default) for none.
    """

    arm = SO101_ARM


SO101Arm.env_class = FlowControlSO101Env
