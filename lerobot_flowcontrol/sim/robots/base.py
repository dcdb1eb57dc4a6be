"""What one arm brings to the tabletop world: the seam a new simulated robot fills in.

The world (:mod:`~lerobot_flowcontrol.sim.scene`), the env (:class:`~lerobot_flowcontrol.sim.tabletop.TabletopEnv`),
the tasks and the scripted expert (:mod:`~lerobot_flowcontrol.sim.experts`) are the same for every
arm. A :class:`SimRobot` says what differs: its MuJoCo model, its table and cameras, its action
units and servo control, its start posture, its reach thresholds, how the expert's Cartesian
motion becomes its command, its push and noise models, and the numbers of its pick and place.
``docs/simulation.md`` shows how to add one.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from lerobot_flowcontrol.core.errors import InvalidInputError

from ..experts import (
    ExecutionNoise,
    ExpertConfig,
    PickPlace,
    SidewaysPush,
)
from ..scene import Table
from ..tasks import ALLOWED_GAPS_CM, TASK_CLASSES, Task


class SimRobot:
    """One simulated arm. Subclasses set the class attributes and implement the methods below."""

    name: ClassVar[str]  # ``--robot``'s value
    label: ClassVar[str]  # for people: "the simulated <label>"
    embodiment: ClassVar  # the Embodiment: joints, units, control rate, kinematics, action spaces
    dataset_robot_type: ClassVar[str]  # the ``robot_type`` written into datasets made from its demos
    env_class: ClassVar[type]  # its env (a TabletopEnv naming this arm)
    table: ClassVar[Table]
    cameras: ClassVar[tuple[str, ...]]  # the observation's cameras (the first is the table's)
    tcp_site: ClassVar[str]  # the MuJoCo site the expert puts on an object (the env's ``tcp_pos``)
    start_q: ClassVar[tuple[float, ...]]  # the start posture, in the robot's joint units
    substeps: ClassVar[int]  # physics steps per control step
    reset_settle_steps: ClassVar[int]  # physics steps the objects settle at reset, the arm held
    reach_height: ClassVar[float]  # the TCP below this (m) over an object counts as "reached" it
    reach_radius: ClassVar[float]  # ... within this distance (xy) of the object's centre
    expert_config_class: ClassVar[type[ExpertConfig]]
    pick_place: ClassVar[PickPlace]
    expert_settle_steps: ClassVar[int]  # steps after the expert's plan runs out
    # The task classes the arm lays out itself (within its reach); the others are the shared ones.
    task_classes: ClassVar[dict[str, type[Task]]] = {}
    task_names: ClassVar[tuple[str, ...]]
    # two_block's keyboard protocol: hold "left" until the gripper is this close (m, sideways) to the
    # left block; the Panda's 5 cm scaled to the arm.
    key_release_margin: ClassVar[float]
    # The simulated operators' distances and speeds (heights, radii, the slowest judged motion) are
    # the Panda's times this: the arm's size.
    operator_scale: ClassVar[float] = 1.0
    handover_s: ClassVar[float] = 1.0  # expert hand-overs: the expert drives this long, then the policy

    # -- the world and the env -------------------------------------------------------------------
    def make_task(self, name: str, gap_cm: int = 4, target: str = "any") -> Task:
        """The task ``name`` on this arm's table, succeeding on ``target``."""
        if name not in self.task_names:
            raise InvalidInputError(
                f"unknown task {name!r} for the simulated {self.name}: it has the tasks {', '.join(self.task_names)}"
            )
        if gap_cm not in ALLOWED_GAPS_CM:
            raise InvalidInputError(f"five_block gap must be one of {ALLOWED_GAPS_CM} (cm), got {gap_cm}")
        cls = self.task_classes.get(name, TASK_CLASSES[name])
        return cls(gap_cm=gap_cm, target=target, table=self.table)

    def make_env(self, task: str = "two_block", **kwargs):
        return self.env_class(task, **kwargs)

    def robot_spec(self):
        """The arm as a MuJoCo spec: its model, servos, the ``tcp_site`` and the wrist camera."""
        raise NotImplementedError

    def bind(self, env) -> None:
        """Look up the arm's joints and actuators in ``env.model``; set ``env._arm_qadr``,
        ``env.q_low`` / ``env.q_high`` (robot units) and what ``command`` needs."""
        raise NotImplementedError

    def action_bounds(self, env) -> tuple[np.ndarray, np.ndarray]:
        """The action space's low and high in ``env.action_mode``."""
        raise NotImplementedError

    def gripper_reading(self, env) -> float:
        """The measured gripper in the embodiment's range (0 = open)."""
        raise NotImplementedError

    def start_posture(self, env, options: dict | None) -> np.ndarray:
        """The joints a reset starts from: ``start_q``, or ``options["q0"]`` (robot units)."""
        if options and "q0" in options:
            return np.asarray(options["q0"], dtype=float)
        return np.asarray(self.start_q, dtype=float)

    def hold_posture(self, env, q0: np.ndarray) -> None:
        """Put the arm at ``q0`` with the gripper open, its servos holding it (``env.q_cmd``)."""
        raise NotImplementedError

    def command(self, env, action: np.ndarray) -> None:
        """Set the servo targets (``env.data.ctrl``, ``env.q_cmd``) for one control step of ``action``."""
        raise NotImplementedError

    # -- the scripted expert -----------------------------------------------------------------------
    def expert_kinematics(self):
        """The Kinematics of the frame the expert moves (``tcp_site``'s)."""
        raise NotImplementedError

    def grasp_frame(self, kin, env) -> np.ndarray:
        """The TCP orientation of a grasp at yaw 0 (fingers closing along world y)."""
        raise NotImplementedError

    def expert_command(self, env, kin, q, pose, v, rot_des, gripper: float) -> np.ndarray:
        """The action that moves the TCP (now at ``pose`` = (p, R), joints ``q`` in rad) with
        velocity ``v`` (m/s) toward orientation ``rot_des``, with the gripper at ``gripper``."""
        raise NotImplementedError

    def expert_hold(self, env, gripper: float) -> np.ndarray:
        """The action that keeps the arm where it is, with the gripper at ``gripper``."""
        raise NotImplementedError

    def execution_noise(self, env, scale: float, rng: np.random.Generator) -> ExecutionNoise:
        """The expert's execution noise process at ``scale`` (rad/s of joint velocity)."""
        return ExecutionNoise(
            n_joints=self.embodiment.n_joints, hz=self.embodiment.control_hz, scale=scale, rng=rng
        )

    def sideways_push(self, prob: float, rng: np.random.Generator, kin, config: ExpertConfig) -> SidewaysPush:
        """A keyboard-like push at the arm's key speed and control rate."""
        raise NotImplementedError

    def perturbed(
        self, env, action: np.ndarray, noise: np.ndarray | None, push: SidewaysPush | None, step: int
    ) -> np.ndarray:
        """What is executed at ``step``: the expert's ``action`` with the noise offset (None: not
        now) and the push (None: none) added in the arm's action units."""
        raise NotImplementedError
