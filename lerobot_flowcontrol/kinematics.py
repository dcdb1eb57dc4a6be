"""Differential inverse kinematics for the Franka Panda (Pinocchio, example-robot-data's URDF).

One small typed API: :class:`PandaKinematics` gives the TCP pose and Jacobian, and
:meth:`PandaKinematics.joint_velocities` turns a Cartesian twist into joint velocities with damped
least squares, a null-space pull toward a home posture, and joint position / velocity limits. It
never returns NaN: near singularities the damping bounds the output, and a non-finite command is
rejected with a clear error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_flowcontrol.sim.robot import ARM_JOINTS, HOME_Q, TCP_FRAME, joint_limits, pinocchio_model


@dataclass
class IKConfig:
    damping: float = 0.05  # DLS lambda: larger is smoother near singularities, less exact elsewhere
    nullspace_gain: float = 0.5  # 1/s pull of the redundant DOF toward ``home``
    limit_margin: float = 0.1  # rad: joint velocities toward a limit are scaled down inside it
    max_joint_velocity: float = 1.0  # rad/s, DROID clips its joint-velocity actions to [-1, 1]
    orientation_weight: float = 1.0


class PandaKinematics:
    def __init__(self, config: IKConfig | None = None, home: np.ndarray | None = None) -> None:
        import pinocchio as pin

        self.pin = pin
        self.config = config or IKConfig()
        self.model = pinocchio_model()
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(TCP_FRAME)
        self.nq = self.model.nq
        self.home = HOME_Q.copy() if home is None else np.asarray(home, float)
        self.q_low, self.q_high, self.v_max = joint_limits()
        self.v_max = np.minimum(self.v_max, self.config.max_joint_velocity)
        self._idx = [self.model.joints[self.model.getJointId(j)].idx_q for j in ARM_JOINTS]

    def _full_q(self, q: np.ndarray) -> np.ndarray:
        full = self.pin.neutral(self.model)
        full[self._idx] = q
        return full

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and rotation (3, 3) in the base frame."""
        pin = self.pin
        fq = self._full_q(np.asarray(q, float))
        pin.forwardKinematics(self.model, self.data, fq)
        pin.updateFramePlacement(self.model, self.data, self.frame_id)
        m = self.data.oMf[self.frame_id]
        return np.array(m.translation), np.array(m.rotation)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """6x7 TCP Jacobian (linear; angular) in the base-aligned frame at the TCP."""
        pin = self.pin
        fq = self._full_q(np.asarray(q, float))
        J = pin.computeFrameJacobian(self.model, self.data, fq, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        return np.array(J[:, self._idx])

    def joint_velocities(self, q: np.ndarray, twist: np.ndarray, *, position_only: bool = False) -> np.ndarray:
        """Joint velocities (7,) that realise ``twist`` = [v (3), w (3)] (or v alone) at ``q``.

        ``position_only`` leaves the orientation free (3-row Jacobian); otherwise a 3-vector twist
        means "translate with zero rotation", which keeps the gripper's orientation.
        """
        q = np.asarray(q, float).reshape(7)
        twist = np.asarray(twist, float).reshape(-1)
        if not (np.isfinite(q).all() and np.isfinite(twist).all()):
            raise ValueError("IK input has NaN/inf entries (joint state or Cartesian command)")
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
        null = np.eye(7) - J_pinv @ J
        qdot += null @ (self.config.nullspace_gain * (self.home - q))
        return self._limit(q, qdot)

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
