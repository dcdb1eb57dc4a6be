"""An :class:`Embodiment`: a robot described once, for everything that needs its layout.

Arm joints and gripper (names, order, units), the action spaces its policies act in, its
kinematics (a URDF with a named end-effector frame) and its control rate (the rate its policies
were trained at). The keyboard path, the policy-side key source, the teleop's action features,
the default steered dims, the recorded ``steer.*`` features, the simulated operators and the
plugin's robots ask it instead of assuming a layout.

An action space's layout (:class:`ActionLayout`) is ``[arm dims..., gripper]``: the arm dims come
first and the gripper is the last dim. In the joint spaces the arm dims are the joints, in the
order of :attr:`Embodiment.joints`; in ``ee_delta`` (LIBERO's 7-D layout, its order and meaning)
they are the end effector's position change (m) and rotation change (axis-angle, rad) over one
control period, in the robot's base frame, for policies trained on end-effector deltas (the key
direction is then the user action, no IK). The values are in these SI units, with the gripper in
the embodiment's ``gripper_range``: LIBERO's own datasets scale the deltas to [-1, 1] (0.05 m and
0.5 rad per unit) and put the gripper at -1 / +1, so a LIBERO-trained checkpoint needs that
rescaling in its processors before it can be steered here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from lerobot_flowcontrol.core.errors import EmbodimentMismatchError

from .kinematics import IKConfig, Kinematics
from .urdf import URDFDescription

JOINT_VELOCITY = "joint_velocity"
JOINT_POSITION = "joint_position"
EE_DELTA = "ee_delta"
ACTION_SPACES = (JOINT_VELOCITY, JOINT_POSITION, EE_DELTA)
JOINT_SPACES = (JOINT_VELOCITY, JOINT_POSITION)
#: ``ee_delta``'s arm features: LeRobot's end-effector delta names (its gamepad / keyboard
#: teleops' ``delta_x`` ..), with the rotation as an axis-angle vector (its ``ee.wx`` ..).
EE_DELTA_NAMES = ("delta_x", "delta_y", "delta_z", "delta_wx", "delta_wy", "delta_wz")


@dataclass(frozen=True)
class ActionLayout:
    """One action space of an embodiment: its feature names, in action order.

    Attributes:
        space: the action space's name.
        names: the action's feature names (a robot's action features, a dataset's ``action`` names).
        arm_dims: the arm's dims (joints, or end-effector translation and rotation): the default
            steered dims.
        gripper_dim: the gripper's dim (the last).
    """

    space: str
    names: tuple[str, ...]
    arm_dims: tuple[int, ...]
    gripper_dim: int

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def is_joint_space(self) -> bool:
        return self.space in JOINT_SPACES


@dataclass(frozen=True)
class Embodiment:
    """A robot as flow control sees it.

    Attributes:
        name: the embodiment's name (``--policy.embodiment``).
        joints: the robot's own arm joint names, the prefixes of its ``<joint>.pos`` features.
        urdf_joints: the same joints as the URDF names them (same order).
        urdf: where the robot's URDF is; ``ee_frame`` its end-effector frame.
        home: the rest posture (rad), also the IK's null-space target.
        control_hz: the control rate its policies were trained at.
        joint_unit: ``rad`` or ``deg``, the unit of the robot's joint features.
        gripper: the gripper's feature prefix; ``gripper_range`` its (open, closed) values.
        action_spaces: the action spaces its policies may use (``joint_velocity``, ``joint_position``,
            ``ee_delta``); the first is the default.
        robot_types: LeRobot robot types (config ``type``) with this layout.
        robot_config: ``(field, value)`` pairs a robot's config must have for this layout (e.g.
            ``use_degrees=True``: the joints in degrees).
        zero_offsets: per-joint offsets, robot units, of the robot's calibrated zero from the URDF's
            zero (``q_urdf = q_robot - zero_offsets``); zeros for a robot calibrated at the URDF's zero.
        key_speed: end-effector speed of a held direction key (m/s), sized to the arm's reach.
        ik: the differential IK's weights and limits.
        workspace_center: the middle of the arm's table workspace (m, base frame): policies that
            take the end effector's position as an input centre it here.
    """

    name: str
    joints: tuple[str, ...]
    urdf_joints: tuple[str, ...]
    urdf: URDFDescription
    ee_frame: str
    home: tuple[float, ...]
    control_hz: int
    joint_unit: str = "rad"
    gripper: str = "gripper"
    gripper_range: tuple[float, float] = (0.0, 1.0)
    action_spaces: tuple[str, ...] = JOINT_SPACES
    robot_types: tuple[str, ...] = ()
    robot_config: tuple[tuple[str, object], ...] = ()
    zero_offsets: tuple[float, ...] | None = None
    key_speed: float = 0.10
    ik: IKConfig = field(default_factory=IKConfig)
    workspace_center: tuple[float, float, float] = (0.5, 0.0, 0.15)

    def __post_init__(self) -> None:
        if len(self.joints) != len(self.urdf_joints) or len(self.home) != len(self.joints):
            raise EmbodimentMismatchError(
                f"embodiment {self.name!r}: joints, urdf_joints and home differ in length"
            )
        if self.joint_unit not in ("rad", "deg"):
            raise EmbodimentMismatchError(f"embodiment {self.name!r}: joint_unit must be 'rad' or 'deg'")
        unknown = [s for s in self.action_spaces if s not in ACTION_SPACES]
        if unknown:
            raise EmbodimentMismatchError(
                f"embodiment {self.name!r}: unknown action spaces {unknown}; known: {list(ACTION_SPACES)}"
            )

    # -- the action layout ----------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def state_dim(self) -> int:
        """Entries of the joint state (arm joints + gripper), :attr:`state_names`."""
        return self.n_joints + 1

    @property
    def arm_dims(self) -> tuple[int, ...]:
        """Dims of the arm joints in a joint action (and the joint state)."""
        return tuple(range(self.n_joints))

    @property
    def gripper_dim(self) -> int:
        """The gripper's dim in a joint action (and the joint state)."""
        return self.n_joints

    @property
    def action_dim(self) -> int:
        """Entries of a joint action (the joint spaces' :meth:`action_layout` ``dim``)."""
        return self.n_joints + 1

    def action_layout(self, action_space: str | None = None) -> ActionLayout:
        """The layout of one of its action spaces (None: the default, the first)."""
        action_space = action_space or self.action_spaces[0]
        self.check_action_space(action_space)
        if action_space == EE_DELTA:
            names = (*EE_DELTA_NAMES, f"{self.gripper}.pos")
            return ActionLayout(action_space, names, tuple(range(len(EE_DELTA_NAMES))), len(EE_DELTA_NAMES))
        suffix = "vel" if action_space == JOINT_VELOCITY else "pos"
        names = (*(f"{j}.{suffix}" for j in self.joints), f"{self.gripper}.pos")
        return ActionLayout(action_space, names, self.arm_dims, self.gripper_dim)

    @property
    def state_names(self) -> list[str]:
        """The robot's joint observation features, in action order."""
        return [f"{j}.pos" for j in self.joints] + [f"{self.gripper}.pos"]

    def action_names(self, action_space: str) -> list[str]:
        return list(self.action_layout(action_space).names)

    def action_space_of(self, action_names) -> str | None:
        """The action space whose action names are ``action_names`` (in order); None if none is."""
        names = list(action_names)
        return next((s for s in self.action_spaces if self.action_names(s) == names), None)

    def check_action_space(self, action_space: str) -> None:
        if action_space not in self.action_spaces:
            raise EmbodimentMismatchError(
                f"action space {action_space!r} is not one of the {self.name} embodiment's {list(self.action_spaces)}"
            )

    # -- units ----------------------------------------------------------------------------------
    def joints_to_rad(self, q) -> np.ndarray:
        """Robot joint values (robot units, calibrated zero) -> URDF angles (rad)."""
        q = np.asarray(q, dtype=float)
        if self.zero_offsets is not None:
            q = q - np.asarray(self.zero_offsets, dtype=float)
        return np.deg2rad(q) if self.joint_unit == "deg" else q

    def joints_from_rad(self, q) -> np.ndarray:
        """URDF angles (rad) -> robot joint values."""
        q = np.asarray(q, dtype=float)
        q = np.rad2deg(q) if self.joint_unit == "deg" else q
        if self.zero_offsets is not None:
            q = q + np.asarray(self.zero_offsets, dtype=float)
        return q

    def rates_from_rad(self, qdot) -> np.ndarray:
        qdot = np.asarray(qdot, dtype=float)
        return np.rad2deg(qdot) if self.joint_unit == "deg" else qdot

    # -- kinematics -----------------------------------------------------------------------------
    def kinematics(self, config: IKConfig | None = None) -> Kinematics:
        """Pinocchio kinematics of the arm joints (radians), loaded from the URDF."""
        return Kinematics(
            self.urdf.text(), self.urdf_joints, self.ee_frame, home=self.home, config=config or self.ik
        )

    # -- matching a robot -----------------------------------------------------------------------
    def missing_features(
        self, observation_features: Mapping, action_features: Mapping | None = None
    ) -> list[str]:
        """The features this embodiment needs that a robot lacks (empty when it fits)."""
        missing = [n for n in self.state_names if n not in observation_features]
        if action_features is not None and not any(
            set(self.action_names(s)) <= set(action_features) for s in self.action_spaces
        ):
            missing += [f"actions {self.action_names(s)}" for s in self.action_spaces]
        return missing

    def check_robot_config(self, robot_type: str | None, robot_config: object) -> None:
        """Refuse a robot config whose units differ (e.g. ``so_follower`` with ``use_degrees=False``)."""
        wrong = [
            (k, getattr(robot_config, k, None), v)
            for k, v in self.robot_config
            if getattr(robot_config, k, None) != v
        ]
        if wrong:
            fixes = ", ".join(f'"{k}": {str(v).lower()}' for k, _, v in wrong)
            raise EmbodimentMismatchError(
                f"the {robot_type} robot has {', '.join(f'{k}={g}' for k, g, _ in wrong)}, but the {self.name} "
                f"embodiment's joints are in {self.joint_unit}: set {fixes} in the robot's config"
            )

    def joint_state(self, observation: Mapping) -> tuple[np.ndarray, float]:
        """Arm joints (robot units) and gripper of a robot observation, read by feature name."""
        missing = [n for n in self.state_names if n not in observation]
        if missing:
            scalars = [k for k, v in observation.items() if np.ndim(v) == 0]
            raise EmbodimentMismatchError(
                f"the observation has no {missing} for the {self.name} embodiment; it has {scalars}. "
                f"Steering needs the robot's joint state by name ({self.state_names})"
            )
        q = np.array([float(observation[f"{j}.pos"]) for j in self.joints])
        return q, float(observation[f"{self.gripper}.pos"])

    def joint_state_from_vector(self, state) -> tuple[np.ndarray, float]:
        """Arm joints and gripper of an ``observation.state`` vector: LeRobot stacks a robot's
        ``.pos`` features in order, which for this layout is :attr:`state_names`."""
        state = np.asarray(state, dtype=float).reshape(-1)
        if state.shape[0] != self.state_dim:
            raise EmbodimentMismatchError(
                f"observation.state has {state.shape[0]} entries, but the {self.name} embodiment's joint "
                f"state has {self.state_dim} ({self.state_names}): steer a policy whose state is the "
                "robot's joints and gripper, or give the key source the robot's observation"
            )
        return state[: self.n_joints].copy(), float(state[self.n_joints])


def match_embodiment(
    embodiments: Sequence[Embodiment],
    observation_features: Mapping,
    action_features: Mapping | None = None,
    robot_type: str | None = None,
) -> Embodiment:
    """The embodiment whose joints and actions a robot's features carry, or a clear error.

    Robots of one feature layout can differ in kinematics: ``robot_type`` (the robot config's
    ``type``) picks among the embodiments that fit.
    """
    fits = [e for e in embodiments if not e.missing_features(observation_features, action_features)]
    typed = [e for e in fits if robot_type is not None and robot_type in e.robot_types]
    if typed:
        return typed[0]
    if len(fits) == 1:
        return fits[0]
    if len(fits) > 1:
        raise EmbodimentMismatchError(
            f"the robot's features fit the embodiments {[e.name for e in fits]} and its type "
            f"{robot_type!r} picks none: name one with --robot.embodiment"
        )
    scalars = [k for k, v in observation_features.items() if not isinstance(v, tuple)]
    acts = list(action_features or [])
    needs = "; ".join(
        f"{e.name}: observation {e.state_names}, actions {e.action_names(e.action_spaces[0])}"
        for e in embodiments
    )
    raise EmbodimentMismatchError(
        f"the robot's features match no embodiment: it has observation {scalars} and actions {acts}; "
        f"flow control needs one of ({needs})"
    )
