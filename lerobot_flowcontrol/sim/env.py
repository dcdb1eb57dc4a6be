"""``FlowControlPandaEnv``: a DROID-like Franka Panda in MuJoCo with the paper's four tasks.

Control at the Panda embodiment's rate (DROID's). Action (8-D, DROID convention): 7 joint velocities in rad/s (clipped to
[-1, 1] as DROID does) + gripper position in [0, 1] (0 open, 1 closed). With
``action_mode="joint_position"`` the first 7 entries are absolute joint targets instead. With
``action_mode="ee_delta"`` the action is 7-D, LIBERO's layout: the TCP's position change (m) and
rotation change (axis-angle, rad) over one control period, in the robot's base frame, + the
gripper; the env turns it into joint velocities with its own differential IK (the embodiment's
damped least squares, with its null-space pull and joint limits: the scripted expert's IK, so an
expert's twist gives the same motion in every mode), clipped to 0.5 m/s and 1.5 rad/s.
Joint velocities are integrated into the servo *target* (``q_cmd += qdot * dt``), which is
re-synchronised to the measured joints when they lag by more than 0.2 rad (e.g. after contact).

Observation (gymnasium Dict, LeRobot's env convention):
``pixels`` = {``scene``, ``wrist``} uint8 HWC images; ``agent_pos`` = 7 joints + gripper
(``observation.state``); ``environment_state`` = object poses (pos xyz + quat wxyz each, in the
task's object order) followed by the fixtures' xy.

``target`` (``two_block``): ``any``, ``left`` or ``right``, which placed block counts as success.
``publish_to_bus``: publish each observation for a simulated operator (see :class:`TabletopEnv`).
``video_size`` (with ``obs_images=False``): the scene camera at that size as ``pixels["video"]``,
the frame ``lerobot-eval`` makes its videos of; 0 (the default) for none.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from lerobot_flowcontrol.core.errors import InvalidInputError
from lerobot_flowcontrol.embodiment import EE_DELTA

from .mujoco_gl import mujoco
from .panda import ARM_JOINTS, EMBODIMENT, FINGER_JOINTS, FINGER_OPEN, HOME_Q
from .scene import build_model
from .tabletop import TabletopEnv
from .tasks import Task, make_task

CONTROL_HZ = EMBODIMENT.control_hz
N_ARM = EMBODIMENT.n_joints
STATE_DIM = EMBODIMENT.state_dim
SUBSTEPS = 33
CAMERAS = ("scene", "wrist")
ACTION_MODES = EMBODIMENT.action_spaces
MAX_JOINT_VEL = 1.0
MAX_EE_SPEED = 0.5  # m/s
MAX_EE_ANGULAR_SPEED = 1.5  # rad/s
RESYNC_RAD = 0.2


def _image_hw(image_size) -> tuple[int, int]:
    hw = (image_size, image_size) if isinstance(image_size, int) else tuple(int(v) for v in image_size)
    if len(hw) != 2 or min(hw) <= 0:
        raise InvalidInputError(f"image_size must be a positive int or (height, width), got {image_size!r}")
    return hw


class FlowControlPandaEnv(TabletopEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}
    embodiment = EMBODIMENT
    control_hz = CONTROL_HZ
    robot = "panda"

    def __init__(
        self,
        task: str = "two_block",
        image_size: int | tuple[int, int] = 224,
        cameras: tuple[str, ...] = CAMERAS,
        action_mode: str = "joint_velocity",
        gap_cm: int = 4,
        max_episode_steps: int | None = None,
        render_mode: str | None = "rgb_array",
        obs_images: bool = True,
        target: str = "any",
        publish_to_bus: bool = False,
        video_size: int = 0,
    ) -> None:
        super().__init__()
        self.publish_to_bus = publish_to_bus
        if action_mode not in ACTION_MODES:
            raise InvalidInputError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        unknown = [c for c in cameras if c not in CAMERAS]
        if unknown:
            raise InvalidInputError(f"unknown cameras {unknown}; available: {CAMERAS}")
        self.task: Task = make_task(task, gap_cm=gap_cm, target=target)
        self.task_name = task
        self.task_description = self.task.instruction
        self.image_hw = _image_hw(image_size)
        self.cameras = tuple(cameras) if obs_images else ()
        self.video_size = 0 if obs_images else int(video_size)
        self.action_mode = action_mode
        self.action_layout = EMBODIMENT.action_layout(action_mode)
        self._ik = EMBODIMENT.kinematics() if action_mode == EE_DELTA else None
        self.render_mode = render_mode
        self._max_episode_steps = max_episode_steps or int(self.task.max_seconds * CONTROL_HZ)
        self.layout = self.task.layout()
        self.model = build_model(self.layout, self.image_hw)
        self.model.opt.timestep = 1.0 / (CONTROL_HZ * SUBSTEPS)
        self.data = mujoco.MjData(self.model)
        self._arm_qadr = np.array([self.model.joint(j).qposadr[0] for j in ARM_JOINTS])
        self._arm_dadr = np.array([self.model.joint(j).dofadr[0] for j in ARM_JOINTS])
        self._finger_qadr = np.array([self.model.joint(j).qposadr[0] for j in FINGER_JOINTS])
        self._arm_act = np.array([self.model.actuator(f"act_{j}").id for j in ARM_JOINTS])
        self._grip_act = self.model.actuator("act_gripper").id
        self._tcp_site = self.model.site("tcp").id
        self.q_low, self.q_high = self.model.jnt_range[[self.model.joint(j).id for j in ARM_JOINTS]].T.copy()
        self._obj_names = [o.name for o in self.layout.objects]
        self._obj_qadr = {n: self.model.joint(f"{n}_free").qposadr[0] for n in self._obj_names}
        self._obj_dadr = {n: self.model.joint(f"{n}_free").dofadr[0] for n in self._obj_names}
        self._fixture_names = [f.name for f in self.layout.fixtures]
        self._renderer: mujoco.Renderer | None = None
        self.q_cmd = HOME_Q.copy()
        self.facts: dict = {}
        self._fixture_xy: dict[str, np.ndarray] = {}
        self._steps = 0
        self._reached: str = ""

        obs = {}
        if (pixels := self._pixels_space()) is not None:
            obs["pixels"] = pixels
        obs["agent_pos"] = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
        n_env = self.layout.environment_state_dim
        obs["environment_state"] = spaces.Box(-np.inf, np.inf, (n_env,), np.float32)
        self.observation_space = spaces.Dict(obs)
        if action_mode == "joint_velocity":
            low = np.r_[-MAX_JOINT_VEL * np.ones(N_ARM), 0.0].astype(np.float32)
            high = np.r_[MAX_JOINT_VEL * np.ones(N_ARM), 1.0].astype(np.float32)
        elif action_mode == EE_DELTA:
            lim = np.r_[np.full(3, MAX_EE_SPEED), np.full(3, MAX_EE_ANGULAR_SPEED)] / CONTROL_HZ
            low, high = np.r_[-lim, 0.0].astype(np.float32), np.r_[lim, 1.0].astype(np.float32)
        else:
            low = np.r_[self.q_low, 0.0].astype(np.float32)
            high = np.r_[self.q_high, 1.0].astype(np.float32)
        self.action_space = spaces.Box(low, high, dtype=np.float32)

    def ee_delta_joint_velocities(self, delta: np.ndarray) -> np.ndarray:
        """The joint velocities (rad/s) that move the commanded TCP by ``delta`` (m, axis-angle rad)
        over one control period: the twist ``delta * rate``, clipped, through the IK at ``q_cmd``."""
        twist = np.asarray(delta, dtype=float) * CONTROL_HZ
        for part, cap in ((slice(0, 3), MAX_EE_SPEED), (slice(3, 6), MAX_EE_ANGULAR_SPEED)):
            n = np.linalg.norm(twist[part])
            if n > cap:
                twist[part] *= cap / n
        return self._ik.joint_velocities(self.q_cmd, twist)

    # -- state access ------------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[self._arm_qadr].copy()

    @property
    def gripper(self) -> float:
        """Measured gripper closure in [0, 1] (1 = closed)."""
        return float(np.clip(1 - self.data.qpos[self._finger_qadr[0]] / FINGER_OPEN, 0, 1))

    @property
    def tcp_pos(self) -> np.ndarray:
        return self.data.site_xpos[self._tcp_site].copy()

    @property
    def tcp_rot(self) -> np.ndarray:
        return self.data.site_xmat[self._tcp_site].reshape(3, 3).copy()

    # -- gym API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        mujoco.mj_resetData(self.model, self.data)
        poses, fixtures, self.facts = self.task.sample(rng)
        for name, xy in fixtures.items():
            bid = self.model.body(name).id
            self.model.body_pos[bid, :2] = xy
            self._fixture_xy[name] = np.asarray(xy, dtype=float)
        for name, pose in poses.items():
            a = self._obj_qadr[name]
            self.data.qpos[a : a + 3] = pose.pos
            self.data.qpos[a + 3 : a + 7] = [np.cos(pose.yaw / 2), 0, 0, np.sin(pose.yaw / 2)]
        q0 = HOME_Q.copy()
        if options and "q0" in options:
            q0 = np.asarray(options["q0"], dtype=float)
        self.data.qpos[self._arm_qadr] = q0
        self.data.qpos[self._finger_qadr] = FINGER_OPEN
        self.q_cmd = q0.copy()
        self.data.ctrl[self._arm_act] = q0
        self.data.ctrl[self._grip_act] = FINGER_OPEN
        mujoco.mj_forward(self.model, self.data)
        # Let objects settle on the table with the arm held.
        for _ in range(60):
            mujoco.mj_step(self.model, self.data)
        self._steps = 0
        self._reached = ""
        return self._observe(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        layout = self.action_layout
        if action.shape != (layout.dim,):
            raise InvalidInputError(
                f"a {self.action_mode} action has {layout.dim} entries ({list(layout.names)}), got shape "
                f"{action.shape}"
            )
        if not np.isfinite(action).all():
            raise InvalidInputError(f"action has NaN/inf entries: {action}")
        dt = 1.0 / CONTROL_HZ
        if self.action_mode in ("joint_velocity", EE_DELTA):
            if self.action_mode == EE_DELTA:
                qdot = self.ee_delta_joint_velocities(action[: len(layout.arm_dims)])
            else:
                qdot = np.clip(action[:N_ARM], -MAX_JOINT_VEL, MAX_JOINT_VEL)
            if np.abs(self.q_cmd - self.q).max() > RESYNC_RAD:
                self.q_cmd = self.q
            self.q_cmd = np.clip(self.q_cmd + qdot * dt, self.q_low, self.q_high)
        else:
            self.q_cmd = np.clip(action[:N_ARM], self.q_low, self.q_high)
        g = float(np.clip(action[layout.gripper_dim], 0.0, 1.0))
        self.data.ctrl[self._arm_act] = self.q_cmd
        self.data.ctrl[self._grip_act] = FINGER_OPEN * (1.0 - g)
        for _ in range(SUBSTEPS):
            mujoco.mj_step(self.model, self.data)
        self._steps += 1
        self._update_reached()
        info = self._info()
        terminated = bool(info["is_success"] or info["failed"])
        truncated = self._steps >= self._max_episode_steps
        return self._observe(), float(info["is_success"]), terminated, truncated, info
