"""Simulated operators: a person at the keyboard who knows the true goal and steers only when the
policy heads the wrong way.

The operator sees the sim (TCP, objects) with a reaction delay, estimates where the arm is
heading from its recent motion, and holds the arrow key(s) toward the goal while the heading is
wrong (or the arm stalls far from it), for at least ``min_press_s`` like a person would, then lets
go. Once it sees the task done it presses ``y`` (mark success). Its goal per task:

- ``two_block``: the ``target`` block (``left``, the minority mode, unless the env's own ``target``
  says otherwise; the same word as ``--env.target``), then the hole;
- ``five_block``: the drawn colour, then the hole;
- ``marker_bowl``: the red marker, then the bowl (a wrong marker in hand: it opens the gripper);
- ``cup_stack``: while a cup is held, the stack, lined up with the held cup to the task's
  ``place_aim_m`` (nesting needs 1.5 cm; the other tasks keep the operator's release radius at the
  TCP); otherwise any cup is fine.

The same object drives both paths: :func:`lerobot_flowcontrol.experiments.rollouts.run_episode`
calls it with the env, and inside ``lerobot-record`` it presses keys of a
:class:`~lerobot_flowcontrol.teleop.keys.ScriptedKeySource` live
(``--teleop.key_source=operator:<skill>[,target=...][,seed=N]``, or ``--policy.key_source=`` under
``lerobot-rollout`` and ``lerobot-eval``), reading the sim that the simulated robot, or under
``lerobot-eval`` the env itself, publishes on the observation bus.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from lerobot_flowcontrol.core.errors import FlowControlError, InvalidInputError
from lerobot_flowcontrol.embodiment import PANDA, Embodiment
from lerobot_flowcontrol.teleop.bus import BUS
from lerobot_flowcontrol.teleop.keymaps import DEFAULT_KEYMAP, KeyState
from lerobot_flowcontrol.teleop.keys import ScriptedKeySource, register_key_source

from .robots import sim_robot_of

# On the Panda; scaled by the simulated robot's operator_scale.
LIFTED_Z = 0.04
GRASP_ZONE_Z = 0.13  # below this, a descending TCP is going for whatever is under it
HELD_RADIUS = 0.05  # an object lifted this close to the TCP (xy) is in hand


@dataclass(frozen=True)
class OperatorSkill:
    reaction_s: float = 0.35  # decisions are made on what was seen this long ago
    aim_noise_m: float = 0.01  # error of the operator's idea of where the goal is (per episode)
    wrong_angle_deg: float = 50.0  # heading further than this from the goal counts as wrong
    min_speed: float = 0.02  # m/s: slower than this, the heading is not judged
    min_press_s: float = 0.4
    release_radius_m: float = 0.03  # let go once this close to the goal (xy)
    lapse_prob: float = 0.0  # per-decision chance of not reacting (attention lapses)


SKILLS: dict[str, OperatorSkill] = {
    "expert": OperatorSkill(reaction_s=0.2, aim_noise_m=0.005, min_press_s=0.3),
    "average": OperatorSkill(),
    "novice": OperatorSkill(
        reaction_s=0.7, aim_noise_m=0.02, wrong_angle_deg=70.0, min_press_s=0.7, lapse_prob=0.1
    ),
}

# The key (of the default "arrows" map) the operator presses for each command it uses.
_KEY_OF = {
    "forward": "up_arrow",
    "backward": "down_arrow",
    "left": "left_arrow",
    "right": "right_arrow",
    "gripper_open": "o",
    "mark_success": "y",
}


class SimulatedOperator:
    """``op(env, step) -> KeyState``: the held keys for this control step (step 0 resets it)."""

    def __init__(
        self,
        skill: OperatorSkill | str = "average",
        target: str | None = None,
        seed: int = 0,
        embodiment: Embodiment = PANDA,
    ) -> None:
        self.skill = SKILLS[skill] if isinstance(skill, str) else skill
        self.hz = embodiment.control_hz
        self.scale = 1.0
        self.target = target
        self.seed = seed
        self.episode = -1
        self.reset()

    def reset(self) -> None:
        self.episode += 1
        self.rng = np.random.default_rng(self.seed + 1009 * self.episode)
        self.aim = self.rng.normal(0.0, self.skill.aim_noise_m * self.scale, 2)
        n = max(1, int(round(self.skill.reaction_s * self.hz)))
        self.seen: deque = deque(maxlen=n + 6)  # delayed snapshots; 5 steps for the heading
        self.pressing: frozenset = frozenset()
        self.pressed_for = 0
        self.marked = False
        self.steered_steps = 0

    # -- what the operator wants --------------------------------------------------------------
    def _target_object(self, env) -> str | None:
        task = env.task_name
        if task == "two_block":
            env_target = getattr(env.task, "target", "any")
            return f"block_{self.target or (env_target if env_target != 'any' else 'left')}"
        if task == "five_block":
            return f"block_{self.target or env.facts['correct_color']}"
        if task == "marker_bowl":
            return f"marker_{self.target or 'red'}"
        return None

    def _snapshot(self, env) -> dict:
        objs = {n: p.copy() for n, (p, _) in env.objects().items()}
        return {
            "tcp": np.array(env.tcp_pos, dtype=float),
            "objects": objs,
            "success": bool(env.evaluate()["is_success"]),
        }

    def _goal_xy(self, env, snap: dict) -> tuple[np.ndarray | None, bool, np.ndarray | None]:
        """The goal's xy as the operator sees it, whether a wrong object is in hand, and the xy of
        the object in hand (None: nothing held)."""
        objs, tcp = snap["objects"], snap["tcp"]
        s = self.scale
        held = [
            n
            for n, p in objs.items()
            if p[2] > LIFTED_Z * s and np.linalg.norm(p[:2] - tcp[:2]) < HELD_RADIUS * s
        ]
        in_hand = objs[held[0]][:2] if held else None
        target = self._target_object(env)
        if env.task_name == "cup_stack":
            if not held:
                return None, False, None
            base = min((n for n in objs if n not in held), key=lambda n: objs[n][2], default=None)
            if base is None:  # every cup is up by the hand (a lifted stack): nowhere to aim
                return None, False, None
            stacked = [
                n for n in objs if n not in held and np.linalg.norm(objs[n][:2] - objs[base][:2]) < 0.03
            ]
            base = max(stacked, key=lambda n: objs[n][2]) if stacked else base
            return objs[base][:2] + self.aim, False, in_hand
        fixture = "bowl" if env.task_name == "marker_bowl" else "hole"
        if target in held:
            return np.asarray(env.fixtures[fixture][:2], dtype=float) + self.aim, False, objs[target][:2]
        return objs[target][:2] + self.aim, bool(held), None

    # -- one step -------------------------------------------------------------------------------
    def __call__(self, env, step: int) -> KeyState:
        if step == 0:
            # Reaction times are in seconds and distances the arm's: read the env's robot.
            self.hz = env.embodiment.control_hz
            self.scale = sim_robot_of(env).operator_scale
            self.reset()
        self.seen.append(self._snapshot(env))
        n = max(1, int(round(self.skill.reaction_s * self.hz)))
        if len(self.seen) <= n:
            return self._hold(frozenset())
        i = len(self.seen) - 1 - n
        snap = self.seen[i]
        if snap["success"] and not self.marked:
            self.marked = True
            return KeyState(frozenset({"mark_success"}))
        keys = self._decide(env, i)
        return self._hold(keys)

    def _hold(self, keys: frozenset) -> KeyState:
        if self.pressing and self.pressed_for < self.skill.min_press_s * self.hz:
            keys = self.pressing  # a person does not tap for one frame
        if keys != self.pressing:
            self.pressing, self.pressed_for = keys, 0
        self.pressed_for += 1
        if keys:
            self.steered_steps += 1
        return KeyState(keys)

    def _decide(self, env, i: int) -> frozenset:
        snap = self.seen[i]
        goal, wrong_in_hand, in_hand = self._goal_xy(env, snap)
        if goal is None:
            return frozenset()
        if wrong_in_hand:
            return frozenset({"gripper_open"})
        if self.skill.lapse_prob and self.rng.random() < self.skill.lapse_prob:
            return self.pressing
        past = self.seen[max(0, i - 5)]
        dt = max(1, i - max(0, i - 5)) / self.hz
        v = (snap["tcp"] - past["tcp"]) / dt
        s = self.scale
        release, min_speed = self.skill.release_radius_m * s, self.skill.min_speed * s
        # A task that needs a precise place (a cup into a cup) is aimed with what is in hand.
        precise = env.task.place_aim_m if in_hand is not None else None
        if precise is not None:
            release = precise
        d = goal - (in_hand if precise is not None else snap["tcp"][:2])
        dist = float(np.linalg.norm(d))
        if dist < release:
            return frozenset()
        speed = float(np.linalg.norm(v[:2]))
        # Going down for a grasp (low already) away from the goal: about to pick the wrong thing.
        descending_off_goal = v[2] < -min_speed and snap["tcp"][2] < GRASP_ZONE_Z * s and dist > 2 * release
        if speed < min_speed:
            wrong = descending_off_goal or (self.pressing and dist > release)
        else:
            cos = float(v[:2] @ d) / (speed * dist)
            limit = self.skill.wrong_angle_deg if not self.pressing else self.skill.wrong_angle_deg / 2
            wrong = cos < np.cos(np.radians(limit)) or descending_off_goal
        if not wrong:
            return frozenset()
        keys = set()
        u = d / dist
        if abs(u[0]) > 0.38:
            keys.add("forward" if u[0] > 0 else "backward")
        if abs(u[1]) > 0.38:
            keys.add("left" if u[1] > 0 else "right")
        return frozenset(keys)


def parse_operator_spec(spec: str) -> tuple[str, dict]:
    """``operator:average,target=left,seed=3`` -> ("average", {"target": "left", "seed": 3})."""
    body = spec.partition(":")[2]
    parts = [p.strip() for p in body.split(",") if p.strip()]
    skill = "average"
    kw: dict = {}
    for p in parts:
        if "=" in p:
            k, v = p.split("=", 1)
            if k == "goal":
                raise InvalidInputError(
                    f"{spec!r}: the operator's goal option is now target=... (as --env.target)"
                )
            if k not in ("target", "seed"):
                raise InvalidInputError(
                    f"unknown operator option {k!r} in {spec!r}; options: target=..., seed=N"
                )
            kw[k] = int(v) if k == "seed" else v
        else:
            skill = p
    if skill not in SKILLS:
        raise InvalidInputError(f"unknown operator skill {skill!r}; choose one of {sorted(SKILLS)}")
    return skill, kw


class OperatorNeedsSimError(FlowControlError, RuntimeError):
    pass


class OperatorKeySource(ScriptedKeySource):
    """A scripted key source whose keys a :class:`SimulatedOperator` presses live, from the sim
    published on the observation bus (``--robot.type=flowcontrol_panda_sim`` or ``flowcontrol_so101_sim``,
    or the ``flowcontrol_panda`` / ``flowcontrol_so101`` envs of ``lerobot-eval``)."""

    def __init__(self, operator: SimulatedOperator, fps: float) -> None:
        super().__init__(fps=fps, schedule=[])
        self.operator = operator
        self.step = 0

    def reset_clock(self) -> None:
        super().reset_clock()
        self.step = 0

    def poll(self) -> KeyState:
        pub = BUS.latest()
        env = None if pub is None else pub.extras.get("env")
        if env is None:
            raise OperatorNeedsSimError(
                "the simulated operator needs the simulation: use --robot.type=flowcontrol_panda_sim or "
                "flowcontrol_so101_sim, or under lerobot-eval --env.type=flowcontrol_panda or flowcontrol_so101 "
                "with --eval.batch_size=1 (the env then runs in lerobot-eval's own process)"
            )
        state = self.operator(env, self.step)
        self.step += 1
        self._live = {_KEY_OF[c] for c in state.held if c in _KEY_OF}
        return super().poll()


def make_operator(spec: str) -> SimulatedOperator:
    skill, kw = parse_operator_spec(spec)
    return SimulatedOperator(skill=skill, **kw)


def operator_key_source(spec: str, fps: float, keymap: dict[str, str]) -> OperatorKeySource:
    """``operator:<skill>[,target=...][,seed=N]``; it presses keys of the default map, whatever ``keymap``."""
    src = OperatorKeySource(make_operator(spec), fps=fps)
    src.keymap = dict(DEFAULT_KEYMAP)
    return src


def register() -> None:
    """Make ``operator:...`` a key source kind (called by the plugin entry module)."""
    register_key_source("operator", operator_key_source)


__all__ = [
    "OperatorSkill",
    "SKILLS",
    "SimulatedOperator",
    "OperatorKeySource",
    "make_operator",
    "operator_key_source",
    "parse_operator_spec",
    "register",
]
