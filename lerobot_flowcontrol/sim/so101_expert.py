"""The SO-101's scripted expert: top-down pick-and-place by position IK on the grasp point.

The SO-101 takes absolute joint targets, so the expert moves a Cartesian target along its
waypoints (at a per-episode speed, slowing near each) and solves the arm's position IK
(:meth:`~lerobot_flowcontrol.embodiment.kinematics.Kinematics.inverse`) from the last commanded
joints: the grasp point at the target, the jaws pointing down, closing across the block. Its
choices and variety are the Panda expert's (:class:`~lerobot_flowcontrol.sim.experts.ExpertConfig`,
distances scaled to the arm); execution noise and sideways pushes are the Panda's joint-velocity
processes integrated over a control period into the executed joint targets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_flowcontrol.core.errors import InvalidInputError
from lerobot_flowcontrol.embodiment.kinematics import rot_z

from . import so101
from .experts import ExecutionNoise, ExpertConfig, SidewaysPush, Waypoint, _grasp_yaw, _yaw_of
from .scene import BLOCK_HALF
from .so101_env import CONTROL_HZ as HZ, EMBODIMENT, N_ARM, START_GRIPPER, FlowControlSO101Env
from .tasks import HOLE_HEIGHT

GRIPPER_OPEN = START_GRIPPER
GRIPPER_CLOSED = 100.0
# The jaws pointing down, closing along world x: the grasp frame's z down, its x backward.
R_DOWN = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass
class SO101ExpertConfig(ExpertConfig):
    """:class:`ExpertConfig` at the SO-101's scale (a 30 cm arm)."""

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


def so101_push(prob: float, rng: np.random.Generator, kin, config: ExpertConfig) -> SidewaysPush:
    """A keyboard-like sideways push at the SO-101's key speed and control rate."""
    # 0.33-1 s long, by default starting in the first half second: while the block choice is made.
    start = config.push_start_steps(HZ, (0, HZ // 2))
    return SidewaysPush(prob=prob, speed=(0.06, 0.14), duration=(HZ // 3, HZ), start=start, rng=rng, kin=kin)


class SO101Expert:
    """Same interface as :class:`~lerobot_flowcontrol.sim.experts.ScriptedExpert` (two_block)."""

    def __init__(
        self, env: FlowControlSO101Env, config: ExpertConfig | None = None, seed: int | None = None
    ) -> None:
        self.env = env
        self.cfg = config or SO101ExpertConfig()
        self.rng = np.random.default_rng(seed)
        self.kin = so101.grasp_kinematics()
        self.retarget_phases = self.cfg.retarget_phases_for(env.task_name)
        self.plan: list[Waypoint] = []
        self.choice: dict = {}
        self.k = 0
        self.hold = 0
        self.done = False

    def reset(self) -> dict:
        rng, cfg = self.rng, self.cfg
        self.speed = float(rng.uniform(*cfg.speed))
        self.h_app = float(rng.uniform(*cfg.approach_height))
        self.k, self.hold, self.done, self.retries = 0, 0, False, 0
        side = "left" if rng.random() < cfg.left_prob else "right"
        self.choice = {"block": side}
        self.plan = self._pick_place(f"block_{side}")
        return dict(self.choice)

    def retarget_nearest(self) -> bool:
        """In one of the config's ``retarget_phases``? Then go for the block nearest the grasp point
        (after a push)."""
        env = self.env
        if self.phase not in self.retarget_phases:
            return False
        tcp = env.tcp_pos[:2]
        names = ("block_left", "block_right")
        nearest = min(names, key=lambda n: float(np.linalg.norm(env.object_pose(n)[0][:2] - tcp)))
        current = self.plan[0].obj
        if nearest == current:
            return False
        self.choice = {
            "block": nearest.removeprefix("block_"),
            "retargeted_from": current.removeprefix("block_"),
        }
        self.plan = self._pick_place(nearest)
        self.k = self.hold = 0
        return True

    def _pick_place(self, obj_name: str) -> list[Waypoint]:
        rng, cfg, env = self.rng, self.cfg, self.env
        pos, quat = env.object_pose(obj_name)
        jit = rng.uniform(-cfg.grasp_jitter, cfg.grasp_jitter, 2)
        yaw = _grasp_yaw(_yaw_of(quat), np.pi / 2)
        hole = np.asarray(env.fixtures["hole"], dtype=float)
        g_pos = np.array([pos[0] + jit[0], pos[1] + jit[1], BLOCK_HALF + 0.002])
        above_obj = np.array([g_pos[0], g_pos[1], self.h_app])
        place_z = HOLE_HEIGHT + BLOCK_HALF + (0.004 if cfg.careful_place else 0.008)
        t = np.array([hole[0], hole[1], place_z])
        above_t = np.array([t[0], t[1], max(self.h_app, place_z + 0.03)])
        lift = np.array([g_pos[0], g_pos[1], max(0.08, self.h_app)])
        mid = (lift + above_t) / 2
        d = above_t[:2] - lift[:2]
        perp = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-9)
        via = np.r_[mid[:2] + perp * rng.uniform(-cfg.via_offset, cfg.via_offset), lift[2]]
        held = obj_name
        track = (lambda: self._aim_held_at(held, hole)) if cfg.careful_place else None  # noqa: E731
        slow = 0.05 if cfg.careful_place else None
        wps = [
            Waypoint(above_obj, yaw, GRIPPER_OPEN, tol=0.008, label="approach"),
            Waypoint(g_pos, yaw, GRIPPER_OPEN, tol=0.003, label="descend"),
            Waypoint(g_pos, yaw, GRIPPER_CLOSED, hold=12, label="grasp"),
            Waypoint(lift, yaw, GRIPPER_CLOSED, tol=0.01, label="lift"),
            Waypoint(via, yaw / 2, GRIPPER_CLOSED, tol=0.02, label="transit"),
            Waypoint(above_t, 0.0, GRIPPER_CLOSED, tol=0.004, label="over_target", track=track),
            Waypoint(t, 0.0, GRIPPER_CLOSED, tol=0.003, label="lower", track=track, max_speed=slow),
            Waypoint(t, 0.0, GRIPPER_OPEN, hold=10, label="release"),
            Waypoint(np.array([t[0], t[1], 0.10]), 0.0, GRIPPER_OPEN, tol=0.015, label="retreat"),
        ]
        for w in wps:
            w.obj = obj_name
        return wps

    def _aim_held_at(self, held: str, xy: np.ndarray) -> np.ndarray:
        obj = self.env.object_pose(held)[0][:2]
        return xy - (obj - self.env.tcp_pos[:2])

    def _retry_if_dropped(self) -> None:
        wp = self.plan[self.k]
        if wp.label != "transit" or self.retries >= 2:
            return
        if self.env.object_pose(wp.obj)[0][2] > 0.025:
            return
        start = self.k - 4
        self.plan[start : start + 9] = self._pick_place(wp.obj)
        self.k, self.hold = start, 0
        self.retries += 1

    @property
    def phase(self) -> str:
        return self.plan[self.k].label if self.k < len(self.plan) else "done"

    def act(self) -> np.ndarray:
        """The clean expert action: joint targets (degrees) and gripper (0-100)."""
        env = self.env
        if self.k >= len(self.plan):
            self.done = True
            return np.r_[env.q_cmd, self.plan[-1].gripper if self.plan else GRIPPER_OPEN].astype(np.float32)
        self._retry_if_dropped()
        wp = self.plan[self.k]
        if wp.track is not None:
            wp.pos = np.r_[wp.track(), wp.pos[2]]
        q = EMBODIMENT.joints_to_rad(env.q_cmd)
        p, _ = self.kin.fk(q)
        err = wp.pos - p
        dist = float(np.linalg.norm(err))
        v = err * 4.0
        n = np.linalg.norm(v)
        cap = min(self.speed, wp.max_speed or self.speed)
        if n > cap:
            v *= cap / n
        q_next = self.kin.inverse(q, p + v / HZ, rot_z(wp.yaw) @ R_DOWN)
        reached = dist < wp.tol and (wp.label != "descend" or env.gripper < GRIPPER_OPEN + 15)
        if wp.hold and reached:
            self.hold += 1
            if self.hold >= wp.hold:
                self.k, self.hold = self.k + 1, 0
        elif reached:
            self.k += 1
        return np.r_[EMBODIMENT.joints_from_rad(q_next), wp.gripper].astype(np.float32)


def run_so101_expert_episode(
    env: FlowControlSO101Env,
    seed: int,
    config: ExpertConfig | None = None,
    noise: float = 0.0,
    on_step=None,
    settle_steps: int = HZ,
    push_prob: float = 0.0,
) -> dict:
    """:func:`~lerobot_flowcontrol.sim.experts.run_expert_episode` for the SO-101 (``settle_steps``:
    one second after the plan runs out)."""
    obs, info = env.reset(seed=seed)
    expert = SO101Expert(env, config, seed=seed + 7919)
    expert.reset()
    jitter = (
        ExecutionNoise(scale=noise, rng=np.random.default_rng(seed + 104729), n_joints=N_ARM, hz=HZ)
        if noise > 0
        else None
    )
    push = (
        so101_push(push_prob, np.random.default_rng(seed + 15485863), expert.kin, expert.cfg)
        if push_prob > 0
        else None
    )
    steps = settle = 0
    phases: list[str] = []
    terminated = truncated = False
    noisy = ("approach", "transit", "retreat")
    while not (terminated or truncated):
        action = expert.act()
        phases.append(expert.phase)
        executed = np.array(action, dtype=np.float64)
        if jitter is not None:
            offset = jitter.advance()
            if expert.phase in noisy:
                executed[:N_ARM] += EMBODIMENT.rates_from_rad(offset) / HZ
        if push is not None:
            qdot = push.joint_velocity(EMBODIMENT.joints_to_rad(env.q_cmd), steps)
            if qdot is not None:
                executed[:N_ARM] += EMBODIMENT.rates_from_rad(qdot) / HZ
            if push.window is not None and steps == push.window[1]:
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
