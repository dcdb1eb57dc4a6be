"""Differential inverse kinematics of any URDF arm (Pinocchio).

One small typed API: :class:`Kinematics` loads a URDF, takes the arm's joint names and the name of
its end-effector frame, and gives the frame's pose and Jacobian; :meth:`Kinematics.joint_velocities`
turns a Cartesian twist into joint velocities with damped least squares, a null-space pull toward
a home posture, and joint position / velocity limits from the URDF. It is sized by the model (the
number of joints named), never NaN: near singularities the damping bounds the output, and a
non-finite command is rejected with a clear error.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lerobot_flowcontrol.core.errors import EmbodimentMismatchError, SteeringInputError


@dataclass(frozen=True)
class IKConfig:
    damping: float = 0.05  # DLS lambda: larger is smoother near singularities, less exact elsewhere
    nullspace_gain: float = 0.5  # 1/s pull of the redundant DOF toward ``home``
    limit_margin: float = 0.1  # rad: joint velocities toward a limit are scaled down inside it
    max_joint_velocity: float = 1.0  # rad/s, DROID clips its joint-velocity actions to [-1, 1]
    orientation_weight: float = 1.0


@functools.cache
def pinocchio_model(urdf_text: str):
    import pinocchio as pin

    return pin.buildModelFromXML(urdf_text)


class Kinematics:
    """Forward kinematics, Jacobian and differential IK of the joints ``joints`` of a URDF model.

    Raises :class:`EmbodimentMismatchError` when the URDF lacks the frame or a joint.
    """

    def __init__(
        self,
        urdf_text: str,
        joints: Sequence[str],
        frame: str,
        home: Sequence[float] | None = None,
        config: IKConfig | None = None,
    ) -> None:
        import pinocchio as pin

        self.pin = pin
        self.config = config or IKConfig()
        self.model = pinocchio_model(urdf_text)
        self.data = self.model.createData()
        self.joints = tuple(joints)
        missing = [j for j in self.joints if not self.model.existJointName(j)]
        if missing:
            have = [n for n in self.model.names if n != "universe"]
            raise EmbodimentMismatchError(f"the URDF has no joints {missing}; it has {have}")
        if not self.model.existFrame(frame):
            raise EmbodimentMismatchError(
                f"the URDF has no frame {frame!r}; name one of its frames "
                f"(e.g. {[f.name for f in self.model.frames][-5:]})"
            )
        self.frame = frame
        self.frame_id = self.model.getFrameId(frame)
        self.nq = self.model.nq
        self.n = len(self.joints)
        ids = [self.model.getJointId(j) for j in self.joints]
        self._idx = [self.model.joints[i].idx_q for i in ids]
        idx_v = [self.model.joints[i].idx_v for i in ids]
        self.q_low = np.asarray(self.model.lowerPositionLimit)[self._idx].copy()
        self.q_high = np.asarray(self.model.upperPositionLimit)[self._idx].copy()
        self.v_max = np.minimum(
            np.asarray(self.model.velocityLimit)[idx_v].copy(), self.config.max_joint_velocity
        )
        self.home = np.zeros(self.n) if home is None else np.asarray(home, float).copy()
        if self.home.shape != (self.n,):
            raise EmbodimentMismatchError(f"home posture has {self.home.size} values for {self.n} joints")

    def _full_q(self, q: np.ndarray) -> np.ndarray:
        full = self.pin.neutral(self.model)
        full[self._idx] = q
        return full

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Frame position (3,) and rotation (3, 3) in the base frame."""
        pin = self.pin
        fq = self._full_q(np.asarray(q, float))
        pin.forwardKinematics(self.model, self.data, fq)
        pin.updateFramePlacement(self.model, self.data, self.frame_id)
        m = self.data.oMf[self.frame_id]
        return np.array(m.translation), np.array(m.rotation)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """6 x n frame Jacobian (linear; angular) in the base-aligned frame at the end effector."""
        pin = self.pin
        fq = self._full_q(np.asarray(q, float))
        J = pin.computeFrameJacobian(self.model, self.data, fq, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        return np.array(J[:, self._idx])

    def joint_velocities(
        self, q: np.ndarray, twist: np.ndarray, *, position_only: bool = False
    ) -> np.ndarray:
        """Joint velocities (n,) that realise ``twist`` = [v (3), w (3)] (or v alone) at ``q``.

        ``position_only`` leaves the orientation free (3-row Jacobian); otherwise a 3-vector twist
        means "translate with zero rotation", which keeps the gripper's orientation.
        """
        q = np.asarray(q, float).reshape(-1)
        if q.shape != (self.n,):
            raise EmbodimentMismatchError(
                f"IK got {q.size} joint values for the {self.n} joints {list(self.joints)}"
            )
        twist = np.asarray(twist, float).reshape(-1)
        if not (np.isfinite(q).all() and np.isfinite(twist).all()):
            raise SteeringInputError("IK input has NaN/inf entries (joint state or Cartesian command)")
        if twist.size == 3 and not position_only:
            twist = np.r_[twist, 0.0, 0.0, 0.0]
        J = self.jacobian(q)
        if position_only:
            J, twist = J[:3], twist[:3]
        else:
            w = np.r_[np.ones(3), self.config.orientation_weight * np.ones(3)]
            J, twist = J * w[:, None], twist * w
        lam2 = self.config.damping**2
        JJt = J @ J.T + lam2 * np.eye(J.shape[0])
        J_pinv = J.T @ np.linalg.solve(JJt, np.eye(J.shape[0]))
        qdot = J_pinv @ twist
        null = np.eye(self.n) - J_pinv @ J
        qdot += null @ (self.config.nullspace_gain * (self.home - q))
        return self._limit(q, qdot)

    def inverse(
        self,
        q0: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray | None = None,
        iterations: int = 5,
    ) -> np.ndarray:
        """Joint positions (n,) near ``q0`` that put the frame at ``position`` (and ``rotation``).

        Damped least squares on the pose error, ``iterations`` Newton steps from ``q0``, the
        orientation weighed by the config's ``orientation_weight`` and the result clipped to the
        joint limits: a best fit, never NaN, when the pose is out of reach (the typical caller
        tracks a path in small steps, each starting from the last solution).
        """
        q = np.asarray(q0, float).reshape(-1).copy()
        if q.shape != (self.n,):
            raise EmbodimentMismatchError(
                f"IK got {q.size} joint values for the {self.n} joints {list(self.joints)}"
            )
        target = np.asarray(position, float).reshape(3)
        finite = np.isfinite(q).all() and np.isfinite(target).all()
        if rotation is not None:
            rotation = np.asarray(rotation, float).reshape(3, 3)
            finite = finite and np.isfinite(rotation).all()
        if not finite:
            raise SteeringInputError("IK input has NaN/inf entries (joint state or target pose)")
        start = q.copy()
        w = np.r_[np.ones(3), self.config.orientation_weight * np.ones(3)]
        lam2 = self.config.damping**2
        for _ in range(iterations):
            p, R = self.fk(q)
            J = self.jacobian(q)
            if rotation is None:
                J, err = J[:3], target - p
            else:
                J, err = J * w[:, None], np.r_[target - p, rotation_error(R, rotation)] * w
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(J.shape[0]), err)
            q = np.clip(q + dq, self.q_low, self.q_high)
        return q if np.isfinite(q).all() else start  # never a jump: stay where it started

    def _limit(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        m = self.config.limit_margin
        # Slow down motion into a joint limit, linearly to zero at the limit.
        to_high = np.clip((self.q_high - q) / m, 0.0, 1.0)
        to_low = np.clip((q - self.q_low) / m, 0.0, 1.0)
        qdot = np.where(qdot > 0, qdot * to_high, qdot * to_low)
        # Uniform scaling keeps the direction of the Cartesian motion.
        ratio = np.max(np.abs(qdot) / self.v_max)
        if ratio > 1.0:
            qdot = qdot / ratio
        return np.nan_to_num(qdot, nan=0.0, posinf=0.0, neginf=0.0)


def rotation_error(R_current: np.ndarray, R_target: np.ndarray) -> np.ndarray:
    """Axis-angle vector (base frame) that rotates ``R_current`` onto ``R_target``."""
    import pinocchio as pin

    return np.array(pin.log3(R_target @ R_current.T))


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
