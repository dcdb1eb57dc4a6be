"""The paper's four tasks: layout, seeded initial state and success test, for any arm.

All distances in metres, in the robot base frame (+x forward, +y left, table top z = 0). A task
is made for an arm (``lerobot_flowcontrol.sim.robots.make_task``): on the arm's table, and laid
out within its reach where the arm says so (the SO-101's ``two_block``). Randomisation ranges
(uniform, from the episode seed), as laid out for the Panda:

- ``two_block``: hole at (0.55, 0) +- 1 cm; red blocks 10 cm left/right of it, +- 1 cm each, yaw +- 10 deg.
- ``five_block``: blocks red, black, yellow, blue, green in a line along y at x = 0.56 with a gap of
  0, 2 or 4 cm between blocks (``gap_cm``); line centre +- 1 cm; hole at (0.40, 0) +- 1 cm.
  A correct colour is drawn per episode (``info["correct_color"]``); the instruction stays ambiguous.
- ``marker_bowl``: red, black, blue markers (10 x 1.6 x 1.6 cm boxes, so they cannot roll, as the
  taped markers in the paper) 10 cm apart along y at x = 0.45 +- 1 cm, colour order shuffled;
  bowl (inner radius 6.5 cm) at (0.64, 0) +- 1 cm.
- ``cup_stack``: three identical tapered cups anywhere in x in [0.38, 0.62], y in [-0.22, 0.22], at
  least 13 cm apart; 2-minute limit.

``two_block`` takes a ``target``: ``any`` (default: either block in the hole succeeds), ``left`` or
``right`` (only that block counts), so a success rate measures whether a person's intent was
followed. The simulated operator's goal is the same word.

"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_flowcontrol.core.errors import InvalidInputError

from .scene import BLOCK_HALF, CUP_HEIGHT, Fixture, FreeObject, SceneLayout, Table

TASKS = ("two_block", "five_block", "marker_bowl", "cup_stack")
FIVE_COLORS = ("red", "black", "yellow", "blue", "green")
MARKER_COLORS = ("red", "black", "blue")
ALLOWED_GAPS_CM = (0, 2, 4)
CUP_ORDERS = ("random", "index")  # cup_stack demos: the scripted expert's stacking order
# The scripted experts' phases before the transit, in which a push may change their target
# (make-demos --retarget-phases); in the last two the expert first puts the object in its gripper
# back down.
RETARGET_PHASES = ("approach", "descend", "grasp", "lift")
PUT_BACK_PHASES = ("grasp", "lift")
# How a push changes the target (ExpertConfig.push_retarget): "nearest", once it ends, the object
# the arm is then nearest; "toward", as soon as it shows, the next object in its direction.
PUSH_RETARGETS = ("nearest", "toward")
TARGETS = ("any", "left", "right")  # two_block's: which placed block counts as success
HOLE_INNER = 0.02  # inner half-width: 4 cm opening, 6 cm outside
HOLE_HEIGHT = 0.02
NEST_XY = 0.015  # cup_stack: a cup nests in the one below within this (m, xy between centres)
BOWL_INNER = 0.065
BOWL_HEIGHT = 0.035
MARKER_HALF = (0.05, 0.008, 0.008)


@dataclass
class ObjectPose:
    pos: np.ndarray
    yaw: float = 0.0


def _u(rng, lo, hi):
    return float(rng.uniform(lo, hi))


class Task:
    name: str = ""
    instruction: str = ""
    max_seconds: float = 30.0
    targets: tuple[str, ...] = ("any",)  # what ``target`` may be for this task
    # How close (m, xy) a person steers the *held* object over its goal before letting go; None:
    # the operator's own release radius, at the TCP (a hole or a bowl forgives a few centimetres).
    place_aim_m: float | None = None

    def __init__(self, gap_cm: int = 4, target: str = "any", *, table: Table) -> None:
        """``table``: the arm's (its ``SimRobot.table``); off it, an object counts as dropped."""
        if target not in self.targets:
            raise InvalidInputError(
                f"the {self.name} task's target must be one of {', '.join(self.targets)}; got {target!r}"
            )
        self.gap_cm = gap_cm
        self.target = target
        self.table = table

    def layout(self) -> SceneLayout:
        raise NotImplementedError

    def sample(
        self, rng: np.random.Generator
    ) -> tuple[dict[str, ObjectPose], dict[str, tuple[float, float]], dict]:
        """Object poses, fixture positions and episode facts (e.g. the correct colour)."""
        raise NotImplementedError

    def evaluate(
        self, objects: dict[str, tuple[np.ndarray, np.ndarray]], fixtures: dict[str, np.ndarray], facts: dict
    ) -> dict:
        """``objects``: name -> (pos, quat wxyz). Returns at least ``is_success`` and ``failed``."""
        raise NotImplementedError

    # -- shared tests -------------------------------------------------------------------------
    def off_table(self, pos: np.ndarray) -> bool:
        return bool(
            pos[2] < -0.05
            or abs(pos[0] - self.table.center_x) > self.table.half_size[0] + 0.02
            or abs(pos[1]) > self.table.half_size[1] + 0.02
        )

    @staticmethod
    def in_hole(pos: np.ndarray, hole_xy: np.ndarray) -> bool:
        """Centre within the 4 cm opening and down inside the ring (not resting on a wall)."""
        d = np.abs(pos[:2] - hole_xy)
        return bool(d.max() < HOLE_INNER and pos[2] < HOLE_HEIGHT)


class TwoBlock(Task):
    name = "two_block"
    instruction = "put the block in the hole"
    max_seconds = 20.0
    hole_x: float = 0.55
    block_dy: float = 0.10  # blocks this far left / right of the hole
    targets = TARGETS

    def layout(self) -> SceneLayout:
        return SceneLayout(
            objects=[FreeObject("block_left", "block", "red"), FreeObject("block_right", "block", "red")],
            fixtures=[Fixture("hole", "hole", (self.hole_x, 0.0), HOLE_INNER, HOLE_HEIGHT)],
        )

    def sample(self, rng):
        hole = np.array([self.hole_x + _u(rng, -0.01, 0.01), _u(rng, -0.01, 0.01)])
        poses = {}
        for name, side in (("block_left", 1.0), ("block_right", -1.0)):
            p = np.array(
                [
                    hole[0] + _u(rng, -0.01, 0.01),
                    hole[1] + side * self.block_dy + _u(rng, -0.01, 0.01),
                    BLOCK_HALF,
                ]
            )
            poses[name] = ObjectPose(p, _u(rng, -np.pi / 18, np.pi / 18))
        return poses, {"hole": tuple(hole)}, {}

    def evaluate(self, objects, fixtures, facts):
        placed = [n for n in ("block_left", "block_right") if self.in_hole(objects[n][0], fixtures["hole"])]
        failed = any(self.off_table(objects[n][0]) for n in objects)
        counts = placed if self.target == "any" else [n for n in placed if n == f"block_{self.target}"]
        return {
            "is_success": bool(counts) and not failed,
            "failed": failed,
            "placed": placed[0].removeprefix("block_") if placed else "",
        }


class FiveBlock(Task):
    name = "five_block"
    instruction = "put the block in the hole"
    max_seconds = 20.0

    def layout(self) -> SceneLayout:
        return SceneLayout(
            objects=[FreeObject(f"block_{c}", "block", c) for c in FIVE_COLORS],
            fixtures=[Fixture("hole", "hole", (0.40, 0.0), HOLE_INNER, HOLE_HEIGHT)],
        )

    def block_y_offsets(self) -> np.ndarray:
        pitch = 2 * BLOCK_HALF + self.gap_cm / 100 + 0.0005  # 0.5 mm so 0 cm blocks just touch
        return (np.arange(5) - 2) * pitch

    def sample(self, rng):
        hole = np.array([0.40 + _u(rng, -0.01, 0.01), _u(rng, -0.01, 0.01)])
        cx, cy = 0.56 + _u(rng, -0.01, 0.01), _u(rng, -0.01, 0.01)
        poses = {
            f"block_{c}": ObjectPose(np.array([cx, cy + dy, BLOCK_HALF]))
            for c, dy in zip(FIVE_COLORS, self.block_y_offsets(), strict=True)
        }
        correct = FIVE_COLORS[int(rng.integers(5))]
        return poses, {"hole": tuple(hole)}, {"correct_color": correct}

    def evaluate(self, objects, fixtures, facts):
        placed = [n.removeprefix("block_") for n in objects if self.in_hole(objects[n][0], fixtures["hole"])]
        failed = any(self.off_table(objects[n][0]) for n in objects)
        # At 0 cm two blocks can go in together; counts if the prompted one is among them (paper).
        ok = facts["correct_color"] in placed and not failed
        return {
            "is_success": ok,
            "failed": failed,
            "placed": ",".join(placed),
            "correct_color": facts["correct_color"],
        }


class MarkerBowl(Task):
    name = "marker_bowl"
    instruction = "put the red marker in the bowl"
    max_seconds = 25.0

    def layout(self) -> SceneLayout:
        return SceneLayout(
            objects=[FreeObject(f"marker_{c}", "marker", c, MARKER_HALF) for c in MARKER_COLORS],
            fixtures=[Fixture("bowl", "bowl", (0.64, 0.0), BOWL_INNER, BOWL_HEIGHT)],
        )

    def sample(self, rng):
        bowl = np.array([0.64 + _u(rng, -0.01, 0.01), _u(rng, -0.01, 0.01)])
        order = list(rng.permutation(len(MARKER_COLORS)))
        x0 = 0.45 + _u(rng, -0.01, 0.01)
        poses = {}
        for slot, ci in enumerate(order):
            y = (slot - 1) * 0.10 + _u(rng, -0.005, 0.005)
            poses[f"marker_{MARKER_COLORS[ci]}"] = ObjectPose(
                np.array([x0, y, MARKER_HALF[2]]), _u(rng, -0.1, 0.1)
            )
        return poses, {"bowl": tuple(bowl)}, {"order": [MARKER_COLORS[i] for i in order]}

    def in_bowl(self, pos, bowl_xy) -> bool:
        return bool(np.linalg.norm(pos[:2] - bowl_xy) < BOWL_INNER - 0.01 and pos[2] < BOWL_HEIGHT + 0.01)

    def evaluate(self, objects, fixtures, facts):
        inside = [n.removeprefix("marker_") for n in objects if self.in_bowl(objects[n][0], fixtures["bowl"])]
        failed = any(self.off_table(objects[n][0]) for n in objects) or any(c != "red" for c in inside)
        return {"is_success": "red" in inside and not failed, "failed": failed, "placed": ",".join(inside)}


class CupStack(Task):
    name = "cup_stack"
    instruction = "stack the cups"
    max_seconds = 120.0
    # A cup nests only within NEST_XY of the one below; a person lines it up inside that, with
    # room for the set-down to drift.
    place_aim_m = 0.01

    def layout(self) -> SceneLayout:
        return SceneLayout(objects=[FreeObject(f"cup_{i}", "cup", "cup") for i in range(3)])

    def sample(self, rng):
        for _ in range(1000):
            pts = np.stack([rng.uniform([0.38, -0.22], [0.62, 0.22]) for _ in range(3)])
            d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(3)
            if d.min() > 0.13:
                break
        poses = {f"cup_{i}": ObjectPose(np.array([*pts[i], 0.0]), _u(rng, -np.pi, np.pi)) for i in range(3)}
        return poses, {}, {}

    @staticmethod
    def upright(quat) -> bool:
        w, x, y, z = quat
        return bool(1 - 2 * (x * x + y * y) > 0.85)  # z axis of the cup vs world z

    def evaluate(self, objects, fixtures, facts):
        cups = sorted(objects.values(), key=lambda pq: pq[0][2])
        failed = any(self.off_table(p) for p, _ in cups)
        pos = np.stack([p for p, _ in cups])
        xy_ok = np.linalg.norm(pos[:, None, :2] - pos[None, :, :2], axis=-1).max() < NEST_XY
        dz = np.diff(pos[:, 2])
        nested = bool((dz > 0.003).all() and (dz < CUP_HEIGHT * 0.8).all())
        ok = bool(xy_ok and nested and all(self.upright(q) for _, q in cups)) and not failed
        n_stacked = int(ok) * 3 or (2 if self._pair_nested(pos) else 1)
        return {"is_success": ok, "failed": failed, "stacked": n_stacked}

    @staticmethod
    def _pair_nested(pos) -> bool:
        for i in range(3):
            for j in range(3):
                if (
                    i != j
                    and np.linalg.norm(pos[i, :2] - pos[j, :2]) < NEST_XY
                    and 0.003 < pos[j, 2] - pos[i, 2] < CUP_HEIGHT * 0.8
                ):
                    return True
        return False


TASK_CLASSES: dict[str, type[Task]] = {cls.name: cls for cls in (TwoBlock, FiveBlock, MarkerBowl, CupStack)}
