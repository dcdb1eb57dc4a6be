"""The tabletop world in MuJoCo: the room, the table and its scene camera, each task's objects and
fixtures, built around one arm (:mod:`lerobot_flowcontrol.sim.robots` gives its spec and its table).

Frame: the robot base is the world origin, the table top is z = 0, +x points away from the robot,
+y to its left (the keyboard's "left"), +z up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .mujoco_gl import mujoco

BLOCK_HALF = 0.01  # 2 cm blocks

COLORS = {
    "red": (0.85, 0.1, 0.1, 1),
    "black": (0.08, 0.08, 0.08, 1),
    "yellow": (0.95, 0.85, 0.1, 1),
    "blue": (0.1, 0.25, 0.9, 1),
    "green": (0.1, 0.7, 0.2, 1),
    "wood": (0.62, 0.48, 0.33, 1),
    "grey": (0.55, 0.55, 0.58, 1),
    "white": (0.92, 0.92, 0.92, 1),
    "dark": (0.2, 0.2, 0.22, 1),
    "bowl": (0.85, 0.75, 0.55, 1),
    "cup": (0.95, 0.55, 0.15, 1),
}


@dataclass
class FreeObject:
    """A free body the task reads back: name, kind (block/marker/cup) and colour."""

    name: str
    kind: str
    color: str
    half_size: tuple[float, float, float] = (BLOCK_HALF, BLOCK_HALF, BLOCK_HALF)


@dataclass
class Fixture:
    """A static target (hole or bowl) at ``pos`` with its inner half-width / radius."""

    name: str
    kind: str
    pos: tuple[float, float]
    inner: float
    height: float


# environment_state per object: position xyz + quaternion wxyz; per fixture: its xy.
OBJECT_POSE_DIM = 7
FIXTURE_XY_DIM = 2


@dataclass
class SceneLayout:
    objects: list[FreeObject] = field(default_factory=list)
    fixtures: list[Fixture] = field(default_factory=list)

    @property
    def environment_state_dim(self) -> int:
        """Width of the env's ``environment_state``: each object's pose, then each fixture's xy."""
        return OBJECT_POSE_DIM * len(self.objects) + FIXTURE_XY_DIM * len(self.fixtures)

    def position_slices(self) -> list[list[int]]:
        """``[start, length]`` of every position in the env's ``environment_state`` (each object's
        xyz, then each fixture's xy): the value a policy's ``relative_positions`` takes."""
        n = OBJECT_POSE_DIM * len(self.objects)
        objects = [[OBJECT_POSE_DIM * i, 3] for i in range(len(self.objects))]
        return objects + [[n + FIXTURE_XY_DIM * j, FIXTURE_XY_DIM] for j in range(len(self.fixtures))]


@dataclass(frozen=True)
class Table:
    """Where an arm's tabletop stands: the table (its half sizes and centre, in the arm's base frame),
    the light over it, the scene camera, and where the objects wait before a reset places them."""

    half_size: tuple[float, float, float]
    center_x: float
    light_pos: tuple[float, float, float]
    camera: str  # the scene camera's name (``render()`` shows it)
    camera_pos: tuple[float, float, float]
    camera_target: tuple[float, float, float]
    camera_fovy: float
    spawn_y: tuple[float, float]  # object k waits at (center_x, y0 + dy * k, 0.05)


def add_world(spec: mujoco.MjSpec, table: Table, image_size: tuple[int, int]) -> None:
    """The room around an arm: render settings, the light, the floor, the table and the scene camera."""
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = max(image_size[1], 64)
    spec.visual.global_.offheight = max(image_size[0], 64)
    spec.visual.headlight.ambient = (0.45, 0.45, 0.45)
    spec.visual.headlight.diffuse = (0.5, 0.5, 0.5)
    world = spec.worldbody
    world.add_light(
        name="sun",
        pos=table.light_pos,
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
        size=table.half_size,
        pos=(table.center_x, 0, -table.half_size[2]),
        rgba=COLORS["wood"],
        friction=(1.0, 0.01, 0.001),
    )
    world.add_camera(
        name=table.camera,
        pos=table.camera_pos,
        xyaxes=look_at(table.camera_pos, table.camera_target),
        fovy=table.camera_fovy,
    )


def look_at(pos, target) -> tuple[float, ...]:
    """MuJoCo ``xyaxes`` for a camera at ``pos`` looking at ``target`` with world z up."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, (0, 0, 1.0))
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return (*x, *y)


def _add_free_box(spec, obj: FreeObject, pos, rgba, mass=0.02, friction=(1.2, 0.02, 0.002)):
    body = spec.worldbody.add_body(name=obj.name, pos=pos)
    body.add_freejoint(name=f"{obj.name}_free")
    body.add_geom(
        name=f"{obj.name}_geom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=obj.half_size,
        rgba=rgba,
        mass=mass,
        condim=6,
        friction=friction,
        solref=(0.01, 1),
    )
    return body


def add_hole(spec, fix: Fixture, wall: float = 0.01) -> None:
    """A square ring on the table (outer 6 cm, inner 4 cm as in the paper), as four static walls."""
    x, y = fix.pos
    h = fix.height / 2
    inner = fix.inner
    body = spec.worldbody.add_body(name=fix.name, pos=(x, y, 0))
    c = inner + wall / 2
    for i, (dx, dy, sx, sy) in enumerate(
        [
            (c, 0, wall / 2, inner + wall),
            (-c, 0, wall / 2, inner + wall),
            (0, c, inner, wall / 2),
            (0, -c, inner, wall / 2),
        ]
    ):
        body.add_geom(
            name=f"{fix.name}_wall{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=(sx, sy, h),
            pos=(dx, dy, h),
            rgba=COLORS["grey"],
        )


def add_bowl(spec, fix: Fixture, n: int = 16, wall: float = 0.006) -> None:
    """A shallow round bowl: a disc base and a ring of n wall segments."""
    x, y = fix.pos
    body = spec.worldbody.add_body(name=fix.name, pos=(x, y, 0))
    r = fix.inner
    body.add_geom(
        name=f"{fix.name}_base",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=(r + wall, 0.003, 0),
        pos=(0, 0, 0.003),
        rgba=COLORS["bowl"],
    )
    seg = np.pi * (r + wall) / n * 1.1
    for i in range(n):
        a = 2 * np.pi * i / n
        body.add_geom(
            name=f"{fix.name}_wall{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=(wall / 2, seg, fix.height / 2),
            pos=((r + wall / 2) * np.cos(a), (r + wall / 2) * np.sin(a), fix.height / 2),
            euler=(0, 0, a),
            rgba=COLORS["bowl"],
        )


CUP_RADIUS_BOTTOM = 0.024
CUP_RADIUS_TOP = 0.034
CUP_HEIGHT = 0.07
CUP_WALL = 0.003
CUP_PANELS = 12


def add_cup(spec, obj: FreeObject, pos, rgba, mass=0.03):
    """A tapered open cup (base disc + tilted wall panels); identical cups nest."""
    body = spec.worldbody.add_body(name=obj.name, pos=pos)
    body.add_freejoint(name=f"{obj.name}_free")
    body.add_geom(
        name=f"{obj.name}_base",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=(CUP_RADIUS_BOTTOM, 0.002, 0),
        pos=(0, 0, 0.002),
        rgba=rgba,
        mass=mass * 0.25,
        condim=4,
        friction=(1.0, 0.01, 0.001),
    )
    tilt = np.arctan2(CUP_RADIUS_TOP - CUP_RADIUS_BOTTOM, CUP_HEIGHT)
    r_mid = (CUP_RADIUS_TOP + CUP_RADIUS_BOTTOM) / 2
    half_len = np.hypot(CUP_HEIGHT, CUP_RADIUS_TOP - CUP_RADIUS_BOTTOM) / 2
    seg = np.pi * CUP_RADIUS_TOP / CUP_PANELS * 1.05
    for i in range(CUP_PANELS):
        a = 2 * np.pi * i / CUP_PANELS
        body.add_geom(
            name=f"{obj.name}_wall{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=(CUP_WALL / 2, seg, half_len),
            pos=(r_mid * np.cos(a), r_mid * np.sin(a), CUP_HEIGHT / 2),
            quat=_quat_zy(a, tilt),
            rgba=rgba,
            mass=mass * 0.75 / CUP_PANELS,
            condim=6,
            friction=(1.5, 0.02, 0.002),
            solref=(0.01, 1),
        )
    return body


def _quat_zy(yaw: float, tilt: float) -> tuple[float, float, float, float]:
    """Quaternion (wxyz) of Rz(yaw) @ Ry(tilt): a panel facing outward at ``yaw``, top leaning out."""
    qz = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    qy = np.array([np.cos(tilt / 2), 0, np.sin(tilt / 2), 0])
    w1, x1, y1, z1 = qz
    w2, x2, y2, z2 = qy
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def build_model(arm, layout: SceneLayout, image_size: tuple[int, int] = (224, 224)) -> mujoco.MjModel:
    """Compile ``arm`` (a :class:`~lerobot_flowcontrol.sim.robots.SimRobot`: its MuJoCo spec and its
    table), the room and the layout's objects (initial poses are set at reset)."""
    spec = arm.robot_spec()
    table = arm.table
    add_world(spec, table, image_size)
    for fix in layout.fixtures:
        (add_hole if fix.kind == "hole" else add_bowl)(spec, fix)
    y0, dy = table.spawn_y
    for k, obj in enumerate(layout.objects):
        far = (table.center_x, y0 + dy * k, 0.05)
        rgba = COLORS[obj.color]
        if obj.kind == "cup":
            add_cup(spec, obj, far, rgba)
        else:
            _add_free_box(spec, obj, far, rgba, mass=0.02 if obj.kind == "block" else 0.015)
    model = spec.compile()
    model.light_castshadow[:] = 0
    return model
