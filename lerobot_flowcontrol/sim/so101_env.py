"""``FlowControlSO101Env``: a simulated SO-101 arm in MuJoCo, in ``so101_follower``'s units.

Control at the SO-101 embodiment's rate (30 fps, LeRobot's default for the arm). Action (6-D, what
``so101_follower`` takes): absolute joint targets of ``shoulder_pan, shoulder_lift, elbow_flex,
wrist_flex, wrist_roll`` in degrees (clipped to the URDF's limits) and the gripper in 0-100
(0 open, 100 closed), held by position servos. The calibrated zero is the URDF's zero.

Observation (gymnasium Dict, LeRobot's env convention): ``pixels`` = {``front``, ``wrist``} uint8
HWC images; ``agent_pos`` = the five joints (degrees) and the measured gripper (0-100), the
``observation.state`` of a recording of the real arm; ``environment_state`` = object poses (pos xyz +
quat wxyz each, in the task's object order) followed by the fixtures' xy.

``info``: ``is_success``, ``failed``, ``placed`` (``left`` / ``right`` / ``""``), ``reached`` (the block
the grasp point first went down to: below 4 cm within 2.5 cm of its centre), ``task``.
Task: ``two_block`` (:class:`~lerobot_flowcontrol.sim.tasks.SO101TwoBlock`); ``target`` (``any``,
``left``, ``right``) which placed block counts as success. ``publish_to_bus``: publish each
observation for a simulated operator (see :class:`~lerobot_flowcontrol.sim.tabletop.TabletopEnv`).
``video_size`` (with ``obs_images=False``): the front camera at that size as ``pixels["video"]``,
the frame ``lerobot-eval`` makes its videos of; 0 (the default) for none.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from lerobot_flowcontrol.core.errors import InvalidInputError

from . import so101
from .env import _image_hw
from .mujoco_gl import mujoco
from .tabletop import TabletopEnv
from .tasks import Task, make_task

EMBODIMENT = so101.EMBODIMENT
CONTROL_HZ = EMBODIMENT.control_hz
N_ARM = EMBODIMENT.n_joints
ACTION_DIM = EMBODIMENT.action_dim
SUBSTEPS = 17
CAMERAS = so101.CAMERAS
# The start posture (degrees): jaws down, 11 cm over the workspace's centre, open.
START_Q_DEG = (0.0, -30.0, 30.0, 90.0, 0.0)
START_GRIPPER = 40.0
REACH_HEIGHT = 0.04
REACH_RADIUS = 0.025


class FlowControlSO101Env(TabletopEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}
    embodiment = EMBODIMENT
    control_hz = CONTROL_HZ
    robot = "so101"
    reach_height = REACH_HEIGHT
    reach_radius = REACH_RADIUS
    scene_camera = "front"

    def __init__(
        self,
        task: str = "two_block",
        image_size: int | tuple[int, int] = 224,
        cameras: tuple[str, ...] = CAMERAS,
        max_episode_steps: int | None = None,
        render_mode: str | None = "rgb_array",
        obs_images: bool = True,
        target: str = "any",
        publish_to_bus: bool = False,
        video_size: int = 0,
        action_mode: str = "joint_position",
    ) -> None:
        super().__init__()
        self.publish_to_bus = publish_to_bus
        if action_mode not in EMBODIMENT.action_spaces:
            raise InvalidInputError(
                f"the SO-101 sim acts in {list(EMBODIMENT.action_spaces)} (so101_follower's joint positions); "
                f"got action_mode={action_mode!r}"
            )
        unknown = [c for c in cameras if c not in CAMERAS]
        if unknown:
            raise InvalidInputError(f"unknown cameras {unknown}; available: {CAMERAS}")
        self.task: Task = make_task(task, robot="so101", target=target)
        self.task_name = task
        self.task_description = self.task.instruction
        self.image_hw = _image_hw(image_size)
        self.cameras = tuple(cameras) if obs_images else ()
        self.video_size = 0 if obs_images else int(video_size)
        self.action_mode = action_mode
        self.action_layout = EMBODIMENT.action_layout(action_mode)
        self.render_mode = render_mode
        self._max_episode_steps = max_episode_steps or int(self.task.max_seconds * CONTROL_HZ)
        self.layout = self.task.layout()
        self.model = so101.build_model(self.layout, self.image_hw)
        self.model.opt.timestep = 1.0 / (CONTROL_HZ * SUBSTEPS)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._arm_qadr = np.array([m.joint(j).qposadr[0] for j in so101.ARM_JOINTS])
        self._jaw_qadr = m.joint(so101.JAW_JOINT).qposadr[0]
        self._arm_act = np.array([m.actuator(f"act_{j}").id for j in so101.ARM_JOINTS])
        self._jaw_act = m.actuator(f"act_{so101.JAW_JOINT}").id
        self._grasp_site = m.site("grasp").id
        low, high = m.jnt_range[[m.joint(j).id for j in so101.ARM_JOINTS]].T
        self.q_low, self.q_high = np.rad2deg(low), np.rad2deg(high)
        self._obj_names = [o.name for o in self.layout.objects]
        self._obj_qadr = {n: m.joint(f"{n}_free").qposadr[0] for n in self._obj_names}
        self._fixture_names = [f.name for f in self.layout.fixtures]
        self._renderer: mujoco.Renderer | None = None
        self.q_cmd = np.asarray(START_Q_DEG, dtype=float)
        self.facts: dict = {}
        self._fixture_xy: dict[str, np.ndarray] = {}
        self._steps = 0
        self._reached = ""

        obs = {}
        if (pixels := self._pixels_space()) is not None:
            obs["pixels"] = pixels
        obs["agent_pos"] = spaces.Box(-np.inf, np.inf, (ACTION_DIM,), np.float32)
        n_env = self.layout.environment_state_dim
        obs["environment_state"] = spaces.Box(-np.inf, np.inf, (n_env,), np.float32)
        self.observation_space = spaces.Dict(obs)
        lo_g, hi_g = EMBODIMENT.gripper_range
        self.action_space = spaces.Box(
            np.r_[self.q_low, lo_g].astype(np.float32), np.r_[self.q_high, hi_g].astype(np.float32)
        )

    # -- state access, in the robot's units ----------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        """Measured arm joints (degrees)."""
        return EMBODIMENT.joints_from_rad(self.data.qpos[self._arm_qadr])

    @property
    def gripper(self) -> float:
        """Measured gripper, 0 (open) - 100 (closed)."""
        return float(so101.jaw_to_gripper(self.data.qpos[self._jaw_qadr]))

    @property
    def tcp_pos(self) -> np.ndarray:
        """The grasp point between the jaws (m, base frame)."""
        return self.data.site_xpos[self._grasp_site].copy()

    @property
    def tcp_rot(self) -> np.ndarray:
        return self.data.site_xmat[self._grasp_site].reshape(3, 3).copy()

    # -- gym API ---------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        poses, fixtures, self.facts = self.task.sample(self.np_random)
        for name, xy in fixtures.items():
            self.model.body_pos[self.model.body(name).id, :2] = xy
            self._fixture_xy[name] = np.asarray(xy, dtype=float)
        for name, pose in poses.items():
            a = self._obj_qadr[name]
            self.data.qpos[a : a + 3] = pose.pos
            self.data.qpos[a + 3 : a + 7] = [np.cos(pose.yaw / 2), 0, 0, np.sin(pose.yaw / 2)]
        q0 = np.asarray(START_Q_DEG, dtype=float)
        if options and "q0" in options:
            q0 = np.asarray(options["q0"], dtype=float).reshape(-1)
            if q0.shape != (N_ARM,) or not np.isfinite(q0).all():
                raise InvalidInputError(
                    f"options['q0'] must be {N_ARM} finite joint angles in degrees, got {q0}"
                )
            q0 = np.clip(q0, self.q_low, self.q_high)
        jaw = float(so101.gripper_to_jaw(START_GRIPPER))
        self.data.qpos[self._arm_qadr] = EMBODIMENT.joints_to_rad(q0)
        self.data.qpos[self._jaw_qadr] = jaw
        self.q_cmd = q0.copy()
        self.data.ctrl[self._arm_act] = EMBODIMENT.joints_to_rad(q0)
        self.data.ctrl[self._jaw_act] = jaw
        mujoco.mj_forward(self.model, self.data)
        for _ in range(40):  # objects settle on the table, the arm held
            mujoco.mj_step(self.model, self.data)
        self._steps = 0
        self._reached = ""
        return self._observe(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (ACTION_DIM,):
            raise InvalidInputError(
                f"action must have {ACTION_DIM} entries ({N_ARM} joints in degrees + gripper 0-100), "
                f"got shape {action.shape}"
            )
        if not np.isfinite(action).all():
            raise InvalidInputError(f"action has NaN/inf entries: {action}")
        self.q_cmd = np.clip(action[:N_ARM], self.q_low, self.q_high)
        self.data.ctrl[self._arm_act] = EMBODIMENT.joints_to_rad(self.q_cmd)
        self.data.ctrl[self._jaw_act] = float(so101.gripper_to_jaw(action[N_ARM]))
        for _ in range(SUBSTEPS):
            mujoco.mj_step(self.model, self.data)
        self._steps += 1
        self._update_reached()
        info = self._info()
        terminated = bool(info["is_success"] or info["failed"])
        truncated = self._steps >= self._max_episode_steps
        return self._observe(), float(info["is_success"]), terminated, truncated, info
