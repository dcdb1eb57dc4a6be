"""The scripted expert: IK-based pick-and-place for each task, with controllable choices and noise,
for any arm.

An expert reads the simulator's true state (it is privileged). Its waypoints, choices and timing
are the same for every arm; the arm gives its numbers (:class:`PickPlace`: heights, tolerances,
holds) and turns each step's Cartesian motion toward the waypoint into its command
(``SimRobot.expert_command``: the Panda's joint velocities from damped-least-squares IK or its
TCP delta, the SO-101's joint targets from position IK). Choices (which block, which marker, cup
order) are drawn per episode from :class:`ExpertConfig`; variety comes from a random speed,
approach height, a lateral via point in transit and small grasp offsets, so no two demos are
identical. ``act`` returns the clean expert action; :class:`ExecutionNoise` and
:class:`SidewaysPush` perturb what is *executed* (not what is recorded), so demos also show the
expert recovering from deviations (DART-style).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lerobot_flowcontrol.core.errors import InvalidInputError
from lerobot_flowcontrol.embodiment.kinematics import Kinematics, rot_z

from .scene import BLOCK_HALF, CUP_HEIGHT
from .tabletop import TabletopEnv
from .tasks import CUP_ORDERS, HOLE_HEIGHT, MARKER_COLORS, PUSH_RETARGETS, PUT_BACK_PHASES, RETARGET_PHASES

#: ``push_retarget="toward"``: a push is read as a person's intent once it has moved the arm this
#: long (s): about what the policy's observation history (0.4 s) needs to see it.
PUSH_VISIBLE_S = 0.3
#: ... toward an object at least this far (m, along the push) from the TCP.
PUSH_TOWARD_MIN_M = 0.02

#: ``careful_grasp``: the slow last leg of the descent (m above the grasp, m/s) and the steps
#: held at the bottom with the gripper open before it closes.
CAREFUL_GRASP_HEIGHT = 0.03
CAREFUL_GRASP_SPEED = 0.04
CAREFUL_GRASP_SETTLE = 4


@dataclass
class ExpertConfig:
    """Knobs of the scripted experts (defaults reproduce the paper's autonomous behaviour)."""

    left_prob: float = 0.15  # two_block: the paper's policy took the right block 85% of the time
    wrong_marker_prob: float = 0.47  # marker_bowl: pi0.5-DROID picked a wrong marker in 46.7% of trials
    target_color: str | None = None  # five_block: None = the episode's correct colour
    speed: tuple[float, float] = (0.16, 0.26)  # m/s, drawn per episode
    approach_height: tuple[float, float] = (0.08, 0.12)
    via_offset: float = 0.04  # max lateral detour in transit (m)
    grasp_jitter: float = 0.003
    cup_grasp_slip_prob: float = 0.0  # cup_stack: chance to grasp a cup badly (off-centre)
    # cup_stack: which cup is the base and which goes on it first. "random": a fresh order per
    # episode; "index": cup_1 on cup_0, then cup_2, the order the cups have in the observation.
    # Why: the cups are identical, so under a random order nothing a state policy sees says which
    # cup the demo goes for, and a policy trained on it aimed between the cups.
    cup_order: str = "random"
    # Blocks: aim the held block (not the TCP) at the hole, lower slowly and release just above the
    # rim. The hole leaves 1 cm of play; a learned policy copies the expert's place only as precisely
    # as the demos show it, and a TCP-aimed place carries the grasp offset. No pause above the hole:
    # with one, the policy learnt to hover there until the episode ran out.
    careful_place: bool = False
    # Descend the last few centimetres slowly and settle before closing. After a full-speed descent
    # the expert closes when its command reaches the grasp point while the arm still lags above
    # it; a policy copies that early close with its own error on top, and over a marker only 1.6 cm
    # tall the fingers then close above it (model card: the close heights measured).
    careful_grasp: bool = False
    # Go down from a point above the object off the grasp point by up to this much (m, uniform in
    # x and y), so that every descent ends with a sideways correction onto the object. Without it
    # the expert is already centred when it starts down, and a policy that settled its lateral aim
    # between two blocks 6 cm apart went straight down into the gap (model card: five_block's
    # traces). Keep it under half the objects' spacing, so the object under the gripper is still
    # the one being grasped. 0: off (no draw, so the demos are as before).
    approach_jitter: float = 0.0
    # Sideways pushes (run_expert_episode's push_prob): a push starts within push_start_s seconds
    # after reset (None: the robot's own window, while the choice is made) and changes the target
    # only if it ends while the expert is in one of retarget_phases; after a later push the expert
    # returns to its own target. With "descend" too, the data says that a steer while the arm is
    # already going down means the other object, which marker_bowl needs: its markers are 10 cm
    # apart and the arm starts down at once, so a choice is still changed there. None: the task's
    # default (retarget_phases_for).
    push_start_s: tuple[float, float] | None = None
    retarget_phases: tuple[str, ...] | None = None
    # "nearest": a push that ends nearer another object means that one. Late in an approach the
    # arm is over its object and a push rarely crosses the midpoint, so the demos then recover:
    # they teach a policy to undo a late steer. "toward": PUSH_VISIBLE_S into a push, the next
    # object in its direction is the target, and the rest of the push agrees with the labels: a
    # sideways motion the policy sees means the object it moves toward, whenever it comes.
    push_retarget: str = "nearest"

    def __post_init__(self) -> None:
        if self.cup_order not in CUP_ORDERS:
            raise InvalidInputError(f"cup_order must be one of {CUP_ORDERS}, got {self.cup_order!r}")
        if not 0.0 <= self.approach_jitter <= 0.05:  # 5 cm: half the widest spacing (marker_bowl's)
            raise InvalidInputError(
                f"approach_jitter is in metres, from 0 to 0.05, and under half the objects' spacing "
                f"(five_block: 0.008 / 0.016 / 0.024 at gaps 0 / 2 / 4 cm); got {self.approach_jitter}"
            )
        if self.push_retarget not in PUSH_RETARGETS:
            raise InvalidInputError(
                f"push_retarget must be one of {PUSH_RETARGETS}, got {self.push_retarget!r}"
            )
        if self.retarget_phases is not None:
            self.retarget_phases = tuple(self.retarget_phases)
        bad = [p for p in self.retarget_phases or () if p not in RETARGET_PHASES]
        if bad:
            raise InvalidInputError(
                f"retarget_phases {bad}: a push can change the target only before the transit, in {RETARGET_PHASES}"
            )
        if self.push_start_s is not None:
            a, b = (float(x) for x in self.push_start_s)
            if not (np.isfinite(a) and np.isfinite(b) and 0 <= a <= b):
                raise InvalidInputError(
                    f"push_start_s must be two seconds 0 <= first <= last, got {self.push_start_s}"
                )
            self.push_start_s = (a, b)

    def retarget_phases_for(self, task: str) -> tuple[str, ...]:
        """The phases in which a push retargets on ``task``: the config's, else ("approach",), except
        on five_block, whose pushes return to the expert's own block unless phases are given (its
        shipped recipe's demos were made so), and cup_stack, which has no target to change."""
        if task == "cup_stack":
            if self.retarget_phases:
                raise InvalidInputError(
                    "cup_stack's pushes cannot retarget (the next cup is the order's): leave --retarget-phases out"
                )
            return ()
        if self.retarget_phases is not None:
            return self.retarget_phases
        return () if task == "five_block" else ("approach",)

    def push_start_steps(self, hz: float, default: tuple[int, int]) -> tuple[int, int]:
        """The push's start window in control steps at ``hz`` (``default`` when not set)."""
        if self.push_start_s is None:
            return default
        return int(round(self.push_start_s[0] * hz)), int(round(self.push_start_s[1] * hz))


@dataclass
class Waypoint:
    pos: np.ndarray
    yaw: float
    gripper: float
    hold: int = 0  # extra steps to stay once reached (gripper motion)
    tol: float = 0.008
    label: str = ""
    track: object = None  # callable -> xy: re-aim every step (e.g. the held cup over the stack)
    obj: str = ""  # the object this pick-and-place moves
    max_speed: float | None = None


@dataclass(frozen=True)
class PickPlace:
    """An arm's numbers for the shared pick and place of a block: gripper commands, heights (m),
    waypoint tolerances (m) and holds (control steps). The defaults are the Panda's (the paper's
    arm); markers and cups, the Panda's alone, use its own."""

    gripper_open: float = 0.0
    gripper_closed: float = 1.0
    open_below: float = 0.3  # a descent ends once the measured gripper reads below this (open enough)
    grasp_above: float = 0.004  # the grasp point over the block's centre
    # The release point over the hole's rim + half a block: with careful_place, without.
    place_above: tuple[float, float] = (0.006, 0.012)
    over_target_rise: float = 0.05  # the point over the target at least this far above the place point
    lift_z: float = 0.15  # lift at least this high
    retreat_z: float = 0.15  # and retreat
    tol_approach: float = 0.012
    tol_descend: float = 0.004
    tol_lift: float = 0.015
    tol_transit: float = 0.03
    tol_over: float = 0.01
    tol_lower: float = 0.006
    careful_tols: tuple[float, float] = (0.006, 0.004)  # over the target and lowering, with careful_place
    careful_lower_speed: float = 0.10  # m/s, with careful_place
    grasp_hold: int = 8
    release_hold: int = 6
    tol_retreat: float = 0.02
    keep_block_yaw: bool = True  # place the block at its grasp yaw (else square to the arm's frame)
    dropped_z: float = 0.03  # after the lift an object below this is still on the table: grasp again


def _yaw_of(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _grasp_yaw(object_yaw: float, period: float) -> float:
    """The equivalent grasp yaw (mod ``period``) closest to zero, so the wrist turns least."""
    return float((object_yaw + period / 2) % period - period / 2)


class ScriptedExpert:
    """Plans an episode's pick(s) and place(s) from the env's state and acts on the env's arm."""

    def __init__(self, env: TabletopEnv, config: ExpertConfig | None = None, seed: int | None = None) -> None:
        self.env = env
        arm = env.arm
        self.cfg = config or arm.expert_config_class()
        self.rng = np.random.default_rng(seed)
        self.kin = arm.expert_kinematics()
        self.geometry: PickPlace = arm.pick_place
        # The grasp orientation at yaw 0: "fingers close along world y", so a grasp yaw is the
        # object's own yaw.
        self.R_ref = arm.grasp_frame(self.kin, env)
        self.retarget_phases = self.cfg.retarget_phases_for(env.task_name)
        self.plan: list[Waypoint] = []
        self.choice: dict = {}
        self.k = 0
        self.hold = 0
        self.done = False

    # -- planning ---------------------------------------------------------------------------
    def reset(self) -> dict:
        """Plan the episode from the env's current state; returns the choices made."""
        env, rng, cfg = self.env, self.rng, self.cfg
        self.speed = float(rng.uniform(*cfg.speed))
        self.h_app = float(rng.uniform(*cfg.approach_height))
        self.k, self.hold, self.done, self.retries = 0, 0, False, 0
        self._pick_args: dict = {}
        task = env.task_name
        if task == "two_block":
            side = "left" if rng.random() < cfg.left_prob else "right"
            self.choice = {"block": side}
            self.plan = self._pick_place(f"block_{side}", env.fixtures["hole"], kind="block")
        elif task == "five_block":
            color = cfg.target_color or env.facts["correct_color"]
            self.choice = {"block": color}
            self.plan = self._pick_place(f"block_{color}", env.fixtures["hole"], kind="block")
        elif task == "marker_bowl":
            color = "red"
            if rng.random() < cfg.wrong_marker_prob:
                color = str(rng.choice([c for c in MARKER_COLORS if c != "red"]))
            self.choice = {"marker": color}
            self.plan = self._pick_place(f"marker_{color}", env.fixtures["bowl"], kind="marker")
        elif task == "cup_stack":
            order = [f"cup_{i}" for i in (rng.permutation(3) if cfg.cup_order == "random" else range(3))]
            self.choice = {"order": order}
            base = env.object_pose(order[0])[0]
            self._cup_base = order[0]
            self.plan = []
            for level, name in enumerate(order[1:], start=1):
                self.plan += self._pick_place(name, base[:2], kind="cup", level=level)
        else:  # pragma: no cover - make_task already rejects unknown tasks
            raise InvalidInputError(task)
        return dict(self.choice)

    def retarget_nearest(self) -> bool:
        """In one of the config's ``retarget_phases``? Then go for the candidate object nearest the
        TCP (xy) instead.

        Called after a sideways push: a person who pushes the arm toward the other block means that
        block, so the demo continues to the object the arm now heads for (re-planned from here).
        Returns whether the target changed.
        """
        return self.phase in self.retarget_phases and self._switch_to(self.nearest_candidate())

    def retarget_toward(self, direction_y: float) -> bool:
        """In one of the config's ``retarget_phases``? Then go for the nearest candidate object at
        least ``PUSH_TOWARD_MIN_M`` from the TCP along the push's direction (the sign of
        ``direction_y``); none there (pushed outward): keep the target. Returns whether it changed.
        """
        if self.phase not in self.retarget_phases or direction_y == 0:
            return False
        tcp = self.env.tcp_pos[:2]
        ahead = {
            n: xy
            for n, xy in self._candidates().items()
            if (xy[1] - tcp[1]) * np.sign(direction_y) >= PUSH_TOWARD_MIN_M
        }
        return bool(ahead) and self._switch_to(
            min(ahead, key=lambda n: float(np.linalg.norm(ahead[n] - tcp)))
        )

    def nearest_candidate(self) -> str:
        """The object of the plan's kind (block, marker) nearest the TCP in xy."""
        xy, tcp = self._candidates(), self.env.tcp_pos[:2]
        return min(xy, key=lambda n: float(np.linalg.norm(xy[n] - tcp)))

    def _candidates(self) -> dict[str, np.ndarray]:
        """The xy of each object of the plan's kind (block, marker): what a push may switch to."""
        _, kind, _ = self._pick_args[self.plan[0].obj]
        return {n: pose[0][:2] for n, pose in self.env.objects().items() if n.startswith(f"{kind}_")}

    def _switch_to(self, obj_name: str) -> bool:
        if obj_name == self.plan[0].obj:
            return False
        self.retarget(obj_name)
        return True

    def retarget(self, obj_name: str) -> None:
        """Move ``obj_name`` instead of the plan's object, to the same place, re-planned from its
        first waypoint (the approach). In a phase of ``PUT_BACK_PHASES`` the object in the gripper
        is first set down where the arm is (:meth:`_put_back`)."""
        current = self.plan[0].obj
        target_xy, kind, level = self._pick_args[current]
        if not obj_name.startswith(f"{kind}_") or obj_name not in self.env.objects():
            raise InvalidInputError(
                f"the expert moves a {kind} here, and {obj_name!r} is not one of the scene's"
            )
        if obj_name == current:
            return
        self.choice = {
            kind: obj_name.removeprefix(f"{kind}_"),
            "retargeted_from": current.removeprefix(f"{kind}_"),
        }
        put_back = self._put_back(current, then=obj_name) if self.phase in PUT_BACK_PHASES else []
        self.plan = put_back + self._pick_place(obj_name, target_xy, kind, level)
        self.k = self.hold = 0

    def _put_back(self, held: str, then: str) -> list[Waypoint]:
        """Set ``held`` down below where the arm is, open, and rise: a change of mind after the
        grasp, the first waypoints of ``then``'s plan (``plan[0].obj`` is what the arm goes for).
        Without it a later push toward the other object could only be undone, and a policy trained
        on such demos takes a late press after its grasp for noise."""
        g = self.geometry
        grasp = next(w for w in self.plan if w.label == "grasp" and w.obj == held)
        down = np.r_[self.env.tcp_pos[:2], grasp.pos[2]]
        up = np.r_[down[:2], self.h_app]
        return [
            Waypoint(down, grasp.yaw, g.gripper_closed, tol=g.tol_descend, label="put_back", obj=then),
            Waypoint(down, grasp.yaw, g.gripper_open, hold=g.release_hold, label="put_back", obj=then),
            Waypoint(up, grasp.yaw, g.gripper_open, tol=g.tol_retreat, label="put_back", obj=then),
        ]

    def replan(self) -> None:
        """Plan the pick and place of the object in hand now again, from the arm's state now: the
        answer to a grasp another controller made and missed (the expert opens and goes back for it)."""
        self._replan(self.plan[min(self.k, len(self.plan) - 1)].obj)

    def _replan(self, obj_name: str) -> None:
        """Replace the plan's waypoints for ``obj_name`` with a fresh pick and place, and go to its start."""
        start = next(i for i, w in enumerate(self.plan) if w.obj == obj_name)
        end = start
        while end < len(self.plan) and self.plan[end].obj == obj_name:
            end += 1
        self.plan[start:end] = self._pick_place(obj_name, *self._pick_args[obj_name])
        self.k, self.hold = start, 0

    def skip_passed_approach(self, margin: float = 0.02) -> bool:
        """Go on to the descent when the arm is already below the approach point by ``margin`` (m).

        When another controller drives the arm (``relabel``: the expert labels a policy's states),
        the arm may go down beside the approach point without ever reaching it; the expert's
        answer is then to descend onto the object from where the arm is, not to climb back up.
        Returns whether it skipped.
        """
        if self.phase != "approach" or self.env.tcp_pos[2] > self.plan[self.k].pos[2] - margin:
            return False
        self.k, self.hold = self.k + 1, 0
        return True

    def _via(self, a: np.ndarray, b: np.ndarray, height: float) -> np.ndarray:
        mid = (a + b) / 2
        d = b[:2] - a[:2]
        perp = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-9)
        off = self.rng.uniform(-self.cfg.via_offset, self.cfg.via_offset)
        return np.array([mid[0] + perp[0] * off, mid[1] + perp[1] * off, height])

    def _pick_place(self, obj_name: str, target_xy, kind: str, level: int = 1) -> list[Waypoint]:
        """Waypoints that move ``obj_name`` (from where it is now) to ``target_xy``."""
        rng, cfg, g = self.rng, self.cfg, self.geometry
        pos, quat = self.env.object_pose(obj_name)
        jit = rng.uniform(-cfg.grasp_jitter, cfg.grasp_jitter, 2)
        if kind == "block":
            yaw = _grasp_yaw(_yaw_of(quat), np.pi / 2)
            if self.env.task_name == "five_block":
                # Blocks touch along y: the fingers must close along x, between the rows.
                yaw = yaw + np.pi / 2 if yaw < 0 else yaw - np.pi / 2
            grasp_z = BLOCK_HALF + g.grasp_above
            place_z = HOLE_HEIGHT + BLOCK_HALF + (g.place_above[0] if cfg.careful_place else g.place_above[1])
        elif kind == "marker":
            # Fingers close across the marker's narrow side: hand y along the marker's y.
            yaw = _grasp_yaw(_yaw_of(quat), np.pi)
            grasp_z = 0.011
            place_z = 0.07
        else:  # cup, grasped around the rim from above
            yaw = 0.0
            grasp_z = CUP_HEIGHT - 0.012
            nest = 0.036
            place_z = grasp_z + level * nest + 0.012
        g_pos = np.array([pos[0] + jit[0], pos[1] + jit[1], grasp_z])
        if kind == "cup" and rng.random() < cfg.cup_grasp_slip_prob:
            g_pos[:2] += rng.normal(0, 0.008, 2)
        top = max(self.h_app, place_z + 0.05) if kind == "cup" else self.h_app
        above_obj = np.array([g_pos[0], g_pos[1], top])
        if cfg.approach_jitter:
            above_obj[:2] += rng.uniform(-cfg.approach_jitter, cfg.approach_jitter, 2)
        t = np.array([target_xy[0], target_xy[1], place_z])
        above_t = np.array([t[0], t[1], max(top, place_z + g.over_target_rise)])
        lift = np.array([g_pos[0], g_pos[1], max(g.lift_z, top)])
        place_yaw = yaw if kind == "block" and g.keep_block_yaw else 0.0
        track = slow = None
        over_tol, lower_tol = g.tol_over, g.tol_lower
        if kind == "cup":
            held, base = obj_name, self._cup_base
            track = lambda: self._aim_held_at(held, self.env.object_pose(base)[0][:2])  # noqa: E731
            slow = 0.08
        elif kind == "block" and cfg.careful_place:
            held, goal = obj_name, np.asarray(target_xy, dtype=float)
            track = lambda: self._aim_held_at(held, goal)  # noqa: E731
            slow = g.careful_lower_speed
            over_tol, lower_tol = g.careful_tols
        opened, closed = g.gripper_open, g.gripper_closed
        if cfg.careful_grasp:
            # Both legs are "descend", so a push while going down still retargets.
            descend = [
                Waypoint(g_pos + [0.0, 0.0, CAREFUL_GRASP_HEIGHT], yaw, opened, tol=0.008, label="descend"),
                Waypoint(
                    g_pos,
                    yaw,
                    opened,
                    tol=0.003,
                    hold=CAREFUL_GRASP_SETTLE,
                    label="descend",
                    max_speed=CAREFUL_GRASP_SPEED,
                ),
            ]
        else:
            descend = [Waypoint(g_pos, yaw, opened, tol=g.tol_descend, label="descend")]
        wps = [
            Waypoint(above_obj, yaw, opened, tol=g.tol_approach, label="approach"),
            *descend,
            Waypoint(g_pos, yaw, closed, hold=g.grasp_hold, label="grasp"),
            Waypoint(lift, yaw, closed, tol=g.tol_lift, label="lift"),
            Waypoint(
                self._via(lift, above_t, lift[2]),
                (yaw + place_yaw) / 2,
                closed,
                tol=g.tol_transit,
                label="transit",
            ),
            Waypoint(above_t, place_yaw, closed, tol=over_tol, label="over_target", track=track),
            Waypoint(t, place_yaw, closed, tol=lower_tol, label="lower", track=track, max_speed=slow),
            Waypoint(t, place_yaw, opened, hold=g.release_hold, label="release"),
            Waypoint(
                np.array([t[0], t[1], max(g.retreat_z, above_t[2])]),
                place_yaw,
                opened,
                tol=g.tol_retreat,
                label="retreat",
            ),
        ]
        for w in wps:
            w.obj = obj_name
        self._pick_args[obj_name] = (target_xy, kind, level)
        return wps

    def _retry_if_dropped(self) -> None:
        """After the lift, an object still on the table means the grasp failed: plan it again."""
        wp = self.plan[self.k]
        if wp.label != "transit" or self.retries >= 2:
            return
        if self.env.object_pose(wp.obj)[0][2] > self.geometry.dropped_z + (
            0.0 if "cup" not in wp.obj else 0.03
        ):
            return
        self._replan(wp.obj)
        self.retries += 1

    def _aim_held_at(self, held: str, xy: np.ndarray) -> np.ndarray:
        """TCP xy that puts the *held object* (not the TCP) over ``xy``."""
        obj = self.env.object_pose(held)[0][:2]
        return xy - (obj - self.env.tcp_pos[:2])

    # -- acting -----------------------------------------------------------------------------
    @property
    def phase(self) -> str:
        return self.plan[self.k].label if self.k < len(self.plan) else "done"

    def act(self) -> np.ndarray:
        """The clean expert action for the env's current state, in the env's action mode."""
        env = self.env
        if self.k >= len(self.plan):
            self.done = True
            return env.arm.expert_hold(
                env, self.plan[-1].gripper if self.plan else self.geometry.gripper_open
            )
        self._retry_if_dropped()
        wp = self.plan[self.k]
        if wp.track is not None:
            wp.pos = np.r_[wp.track(), wp.pos[2]]
        q = env.embodiment.joints_to_rad(env.q_cmd)
        p, R = self.kin.fk(q)
        err = wp.pos - p
        dist = float(np.linalg.norm(err))
        # Slow down near the waypoint (P gain), cap at the episode's speed.
        v = err * 4.0
        n = np.linalg.norm(v)
        cap = min(self.speed, wp.max_speed or self.speed)
        if n > cap:
            v *= cap / n
        rot_des = rot_z(wp.yaw) @ self.R_ref
        reached = dist < wp.tol and (wp.label != "descend" or env.gripper < self.geometry.open_below)
        if wp.hold and reached:
            self.hold += 1
            if self.hold >= wp.hold:
                self.k, self.hold = self.k + 1, 0
        elif reached:
            self.k += 1
        return env.arm.expert_command(env, self.kin, q, (p, R), v, rot_des, wp.gripper)


@dataclass
class ExecutionNoise:
    """Smooth (Ornstein-Uhlenbeck) noise for the executed action in transit: a velocity offset per
    control period (joint velocities in rad/s, or a TCP velocity in m/s), which the arm adds to what
    it executes (``SimRobot.perturbed``)."""

    n_joints: int  # entries of the offset
    hz: float  # the arm's control rate
    scale: float = 0.08  # rad/s
    theta: float = 1.5  # 1/s mean reversion
    rng: np.random.Generator = field(default_factory=np.random.default_rng)
    _x: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._x = np.zeros(self.n_joints)

    def advance(self) -> np.ndarray:
        """One control period of the noise process: the offset now."""
        dt = 1.0 / self.hz
        self._x += -self.theta * self._x * dt + self.scale * np.sqrt(2 * self.theta * dt) * self.rng.normal(
            size=self.n_joints
        )
        return self._x


NOISY_PHASES = ("approach", "transit", "retreat")


@dataclass
class SidewaysPush:
    """A keyboard-like push: a Cartesian velocity along +-y added to the *executed* action for a
    short window early in the episode; the recorded action stays the expert's. Its speeds and
    window are the arm's (``SimRobot.sideways_push``).

    Steering moves the arm sideways in just this way, so demos that recover from such pushes keep
    steered states in the data's distribution (the prototype's steered episodes that never picked
    had been pushed into states the expert never visits). After the push the expert goes for the
    object the arm is now nearest to (:meth:`ScriptedExpert.retarget_nearest`): a push toward the
    other block means that block, so the data never teaches the policy to undo a steer.
    """

    kin: Kinematics  # the expert's: the push moves the frame the expert moves
    prob: float = 0.0  # share of episodes with one push
    speed: tuple[float, float] = (0.05, 0.12)  # m/s, like a held arrow key (0.1 m/s)
    duration: tuple[int, int] = (4, 15)  # control steps
    start: tuple[int, int] = (0, 25)  # steps after reset: while the block choice is made
    rng: np.random.Generator = field(default_factory=np.random.default_rng)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.window = None
        if self.prob > 0 and self.rng.random() < self.prob:
            t0 = int(self.rng.integers(self.start[0], self.start[1] + 1))
            n = int(self.rng.integers(self.duration[0], self.duration[1] + 1))
            v = float(self.rng.uniform(*self.speed)) * (1.0 if self.rng.random() < 0.5 else -1.0)
            self.window = (t0, t0 + n, v)

    def active(self, step: int) -> bool:
        return self.window is not None and self.window[0] <= step < self.window[1]

    def joint_velocity(self, q: np.ndarray, step: int) -> np.ndarray | None:
        """The push's joint velocities (rad/s) at ``q`` (rad), or None outside its window."""
        if not self.active(step):
            return None
        return self.kin.joint_velocities(
            q, np.array([0.0, self.window[2], 0.0, 0.0, 0.0, 0.0]), position_only=True
        )


def run_expert_episode(
    env: TabletopEnv,
    seed: int,
    config: ExpertConfig | None = None,
    noise: float = 0.0,
    on_step=None,
    settle_steps: int | None = None,
    push_prob: float = 0.0,
) -> dict:
    """Run one expert episode from ``env.reset(seed=seed)``, on whichever arm ``env`` has.

    ``on_step(obs, action, info)`` sees each step: the observation the action was chosen from,
    the clean expert action, and the info after executing it (with noise and the push, if any).
    When the plan runs out without success, the scene gets ``settle_steps`` more steps (objects
    still falling; default: the arm's ``expert_settle_steps``).
    """
    arm = env.arm
    settle_steps = arm.expert_settle_steps if settle_steps is None else settle_steps
    obs, info = env.reset(seed=seed)
    expert = ScriptedExpert(env, config, seed=seed + 7919)
    expert.reset()
    jitter = arm.execution_noise(env, noise, np.random.default_rng(seed + 104729)) if noise > 0 else None
    push = (
        arm.sideways_push(push_prob, np.random.default_rng(seed + 15485863), expert.kin, expert.cfg)
        if push_prob > 0
        else None
    )
    steps = settle = 0
    phases: list[str] = []
    terminated = truncated = False
    while not (terminated or truncated):
        action = expert.act()
        phases.append(expert.phase)
        offset = jitter.advance() if jitter is not None else None
        noisy = offset if expert.phase in NOISY_PHASES else None
        executed = arm.perturbed(env, action, noisy, push, steps)
        if push is not None and push.window is not None:
            if expert.cfg.push_retarget == "toward":
                shown = min(push.window[0] + round(PUSH_VISIBLE_S * env.control_hz), push.window[1])
                if steps == shown:
                    expert.retarget_toward(push.window[2])
            elif steps == push.window[1]:
                expert.retarget_nearest()
        prev_obs = obs
        obs, _, terminated, truncated, info = env.step(executed)
        if on_step is not None:
            on_step(prev_obs, action, info)
        steps += 1
        if expert.done:
            settle += 1
            if settle > settle_steps:
                break
    return {
        "success": bool(info["is_success"]),
        "steps": steps,
        "choice": dict(expert.choice),
        "info": info,
        "phases": phases,
        "push": None if push is None or push.window is None else list(push.window),
    }
