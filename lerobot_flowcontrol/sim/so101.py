"""The simulated SO-101's MuJoCo side: servos, jaw pads, a grasp point and a wrist camera.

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

import numpy as np

from lerobot_flowcontrol.core.errors import InvalidInputError
from lerobot_flowcontrol.embodiment import SO101

EMBODIMENT = SO101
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
    from .mujoco_gl import mujoco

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
    from .mujoco_gl import mujoco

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


TABLE_HALF = (0.25, 0.30, 0.02)
TABLE_CENTER_X = 0.20
# The usual SO-101 set-up: a camera in front of the arm, facing it, above the workspace.
FRONT_CAMERA_POS = (0.46, 0.0, 0.30)
FRONT_CAMERA_TARGET = (0.17, 0.0, 0.0)
CAMERAS = ("front", "wrist")


def build_model(layout, image_size: tuple[int, int] = (224, 224)):
    """Compile the SO-101, its table, the front camera and the layout's objects."""
    from .mujoco_gl import mujoco
    from .scene import COLORS, _add_free_box, add_hole, look_at

    colors = {**COLORS, "so101": (0.93, 0.9, 0.82, 1)}
    spec = robot_spec(colors)
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = max(image_size[1], 64)
    spec.visual.global_.offheight = max(image_size[0], 64)
    spec.visual.headlight.ambient = (0.45, 0.45, 0.45)
    spec.visual.headlight.diffuse = (0.5, 0.5, 0.5)
    world = spec.worldbody
    world.add_light(
        name="sun",
        pos=(0.3, 0.0, 1.2),
        dir=(0.1, 0.2, -1),
        castshadow=False,
        diffuse=(0.5, 0.5, 0.5),
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
    )
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=(2, 2, 0.1),
        pos=(0, 0, -0.75),
        rgba=(0.3, 0.32, 0.35, 1),
    )
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=TABLE_HALF,
        pos=(TABLE_CENTER_X, 0, -TABLE_HALF[2]),
        rgba=colors["wood"],
        friction=(1.0, 0.01, 0.001),
    )
    world.add_camera(
        name="front", pos=FRONT_CAMERA_POS, xyaxes=look_at(FRONT_CAMERA_POS, FRONT_CAMERA_TARGET), fovy=55
    )
    for fix in layout.fixtures:
        add_hole(spec, fix)
    for k, obj in enumerate(layout.objects):
        _add_free_box(spec, obj, (TABLE_CENTER_X, -0.25 + 0.05 * k, 0.05), colors[obj.color])
    model = spec.compile()
    model.light_castshadow[:] = 0
    return model
