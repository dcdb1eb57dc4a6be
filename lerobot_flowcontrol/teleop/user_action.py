"""Keys -> Cartesian end-effector velocity -> IK -> the user action ``x_user`` in robot units.

``x_user`` has the layout of the policy's action space (arm dims, then the gripper) and spans the
steered chunk steps. For joint-velocity policies (pi0.5-DROID) every step is the IK joint velocity;
for joint-position policies the steps are the joint targets the velocity reaches after 1, 2, ...
control periods (the embodiment's control rate), clipped to the joint limits; for end-effector
delta policies (``ee_delta``, LIBERO's layout) no IK is needed: every step is the key's
translation over one control period and no rotation, which holds the gripper's orientation as the
IK does. Joint values are in the robot's units (the embodiment's ``joint_unit``), the gripper in
its ``gripper_range``. The policy then normalises it with its own statistics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_flowcontrol.core.config import EscalationConfig
from lerobot_flowcontrol.core.errors import EmbodimentMismatchError, InvalidInputError
from lerobot_flowcontrol.embodiment import ACTION_SPACES, EE_DELTA, JOINT_VELOCITY, Embodiment, Kinematics

from .escalation import Escalation
from .keymaps import KeyState


@dataclass
class KeyboardSteeringConfig:
    """``speed``: end-effector speed of a held direction key (m/s); ``action_space``: the policy's.
    None: the embodiment's (its ``key_speed``, its first action space). ``escalation``: the
    policy's ``steering.escalation`` (None: none, the level stays 0).
    """

    speed: float | None = None
    action_space: str | None = None
    escalation: EscalationConfig | None = None

    def __post_init__(self):
        if self.action_space is not None and self.action_space not in ACTION_SPACES:
            raise InvalidInputError(f"action_space must be one of {ACTION_SPACES}, got {self.action_space!r}")
        if self.speed is not None and self.speed <= 0:
            raise InvalidInputError(f"speed must be positive (m/s), got {self.speed}")


@dataclass
class SteeringInput:
    """A raw user action for the policy, and which action dims it steers."""

    action: np.ndarray  # (T, action_dim) robot units
    dims: list[int]
    cartesian: np.ndarray  # (3,) commanded end-effector velocity, m/s
    signature: object = None  # what re-planning compares (the held keys, and the level)
    level: float = 0.0  # the escalation level the action was made at (0: plain flow control)


class KeyboardSteering:
    """Turns held keys into the user action for one embodiment."""

    def __init__(
        self,
        embodiment: Embodiment,
        config: KeyboardSteeringConfig | None = None,
        kinematics: Kinematics | None = None,
    ) -> None:
        self.embodiment = embodiment
        self.config = config or KeyboardSteeringConfig()
        self.speed = self.config.speed if self.config.speed is not None else embodiment.key_speed
        self.layout = embodiment.action_layout(self.config.action_space)
        self.action_space = self.layout.space
        self.kin = kinematics or embodiment.kinematics()
        self.view_yaw = 0.0  # rad about the base z axis: 0 = keys in the base frame
        esc = self.config.escalation
        # Made whenever there is a config: ``enabled`` may be switched while it runs (the play page).
        self.escalation = Escalation(esc, embodiment.control_hz) if esc is not None else None

    def reset(self) -> None:
        """A new episode: the escalation starts again from 0."""
        if self.escalation is not None:
            self.escalation.reset()

    @property
    def level(self) -> float:
        return 0.0 if self.escalation is None else self.escalation.level

    def cartesian_velocity(self, keys: KeyState) -> np.ndarray:
        """The held direction at the key speed, in the robot's base frame; with a ``view_yaw`` the
        keys are relative to a camera's view (forward = away from the camera, left = image left)."""
        v = self.speed * keys.direction
        if self.view_yaw:
            c, s = np.cos(self.view_yaw), np.sin(self.view_yaw)
            v = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])
        return v

    def user_action(
        self, q: np.ndarray, gripper: float, keys: KeyState, horizon: int, ticks: int = 1
    ) -> SteeringInput | None:
        """The user action for the current joint state ``q`` (robot units), or None when no key is
        held. ``ticks``: control ticks since the last call (the escalation advances by them; 0 when
        the same tick is asked again)."""
        emb = self.embodiment
        q = np.asarray(q, dtype=float)
        if q.shape != (emb.n_joints,):
            raise EmbodimentMismatchError(
                f"the {emb.name} embodiment has {emb.n_joints} arm joints {list(emb.joints)}, "
                f"but the joint state has {q.size} values"
            )
        v = self.cartesian_velocity(keys) if keys.active else np.zeros(3)
        level = 0.0
        if self.escalation is not None and self.escalation.config.enabled:
            # The TCP is only read while a direction is held: no key, no forward kinematics.
            tcp = self.kin.fk(emb.joints_to_rad(q))[0] if np.any(v) else None
            self.escalation.update(tcp, v, ticks)
            # Only a direction escalates: a gripper key alone asks for an absolute opening.
            level = self.escalation.level if np.any(v) else 0.0
            v = v * self.config.escalation.speed_scale_at(level)
        if not keys.active:
            return None
        layout = self.layout
        dims = list(layout.arm_dims) if np.any(v) else []
        g = keys.gripper
        if g is not None:
            dims.append(layout.gripper_dim)
            lo, hi = emb.gripper_range
            g_val = float(lo + g * (hi - lo))
        else:
            g_val = float(gripper)
        if self.action_space == EE_DELTA:
            delta = np.r_[v / emb.control_hz, np.zeros(len(layout.arm_dims) - 3)]
            arm = np.repeat(delta[None], horizon, axis=0)
        else:
            q_rad = emb.joints_to_rad(q)
            qdot = self.kin.joint_velocities(q_rad, v) if np.any(v) else np.zeros(emb.n_joints)
            if self.action_space == JOINT_VELOCITY:
                arm = np.repeat(emb.rates_from_rad(qdot)[None], horizon, axis=0)
            else:
                steps = np.arange(1, horizon + 1)[:, None] / emb.control_hz
                arm = emb.joints_from_rad(
                    np.clip(q_rad[None] + steps * qdot[None], self.kin.q_low, self.kin.q_high)
                )
        action = np.concatenate([arm, np.full((horizon, 1), g_val)], axis=1).astype(np.float32)
        # A level step re-plans, as a key change does; at level 0 the keys alone are compared.
        signature = (keys.held, level) if level > 0 else keys.held
        return SteeringInput(action=action, dims=dims, cartesian=v, signature=signature, level=level)
