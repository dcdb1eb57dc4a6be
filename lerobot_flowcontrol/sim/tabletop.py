"""The one tabletop env: an arm (:class:`~lerobot_flowcontrol.sim.robots.SimRobot`) on its table
with a task's objects. It runs the episode (reset, step, verdicts, observations, cameras); the arm
says what differs from one robot to the next (its model, action units and control, the start
posture, the reach thresholds). A robot's env is a subclass that names its arm and documents its
spec (``FlowControlPandaEnv``, ``FlowControlSO101Env``).

With ``publish_to_bus`` (``lerobot-eval`` sets it through the ``EnvConfig``) every observation is
also published on the observation bus, with the env itself, so a simulated operator in the same
process can watch the scene the policy acts in. The joint state is not published: under
``lerobot-eval`` the key source reads it from the policy's own observation.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_flowcontrol.core.errors import InvalidInputError
from lerobot_flowcontrol.teleop.bus import BUS

from .mujoco_gl import mujoco
from .scene import build_model
from .tasks import Task

#: The camera name of the video frame a camera-less observation carries (``video_size``).
VIDEO_CAMERA = "video"


def image_hw(image_size) -> tuple[int, int]:
    hw = (image_size, image_size) if isinstance(image_size, int) else tuple(int(v) for v in image_size)
    if len(hw) != 2 or min(hw) <= 0:
        raise InvalidInputError(f"image_size must be a positive int or (height, width), got {image_size!r}")
    return hw


class TabletopEnv(gym.Env):
    """The tabletop world around ``arm``; a subclass names its arm (``arm = PANDA``) and inherits
    the rest. The arm's facts are class attributes too, so code can ask the class."""

    arm: ClassVar  # the SimRobot a subclass names
    embodiment: ClassVar
    control_hz: ClassVar[int]
    robot: ClassVar[str]  # the arm's name (``panda``, ``so101``): ``--robot``'s value
    reach_height: ClassVar[float]  # the TCP below this (m) over an object counts as "reached" it
    reach_radius: ClassVar[float]  # ... within this distance (xy) of the object's centre
    scene_camera: ClassVar[str]  # what ``render()`` shows
    publish_to_bus: bool = False
    _published: int = 0  # observations published: the key sources' tick (see teleop.bus)
    view_size: tuple[int, int] | None = None  # (h, w) of ``render()``'s picture; None: the cameras' size
    _viewer = None  # the renderer at ``view_size``
    # With no camera in the observation (``obs_images=False``): the scene camera at this height =
    # width as ``pixels[VIDEO_CAMERA]``, 0 for none. ``lerobot-eval`` (LeRobot 0.7) writes its episode
    # videos from the observation's first image, and stops on an env that has none.
    video_size: int = 0

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        arm = cls.__dict__.get("arm")
        if arm is not None:
            cls.embodiment = arm.embodiment
            cls.control_hz = arm.embodiment.control_hz
            cls.robot = arm.name
            cls.reach_height, cls.reach_radius = arm.reach_height, arm.reach_radius
            cls.scene_camera = arm.table.camera
            cls.metadata = {"render_modes": ["rgb_array"], "render_fps": cls.control_hz}

    def __init__(
        self,
        task: str = "two_block",
        *,
        image_size: int | tuple[int, int] = 224,
        cameras: tuple[str, ...] | None = None,
        action_mode: str | None = None,
        gap_cm: int = 4,
        max_episode_steps: int | None = None,
        render_mode: str | None = "rgb_array",
        obs_images: bool = True,
        target: str = "any",
        publish_to_bus: bool = False,
        video_size: int = 0,
    ) -> None:
        super().__init__()
        arm = self.arm
        self.publish_to_bus = publish_to_bus
        action_mode = action_mode or arm.embodiment.action_spaces[0]
        if action_mode not in arm.embodiment.action_spaces:
            raise InvalidInputError(
                f"action_mode must be one of {arm.embodiment.action_spaces} (the simulated {arm.name}'s), "
                f"got {action_mode!r}"
            )
        cameras = arm.cameras if cameras is None else cameras
        unknown = [c for c in cameras if c not in arm.cameras]
        if unknown:
            raise InvalidInputError(f"unknown cameras {unknown}; available: {arm.cameras}")
        self.task: Task = arm.make_task(task, gap_cm=gap_cm, target=target)
        self.task_name = task
        self.task_description = self.task.instruction
        self.image_hw = image_hw(image_size)
        self.cameras = tuple(cameras) if obs_images else ()
        self.video_size = 0 if obs_images else int(video_size)
        self.action_mode = action_mode
        self.action_layout = self.embodiment.action_layout(action_mode)
        self.render_mode = render_mode
        self._max_episode_steps = max_episode_steps or int(self.task.max_seconds * self.control_hz)
        self.layout = self.task.layout()
        self.model = build_model(arm, self.layout, self.image_hw)
        self.model.opt.timestep = 1.0 / (self.control_hz * arm.substeps)
        self.data = mujoco.MjData(self.model)
        arm.bind(self)
        self._tcp_site = self.model.site(arm.tcp_site).id
        self._obj_names = [o.name for o in self.layout.objects]
        self._obj_qadr = {n: self.model.joint(f"{n}_free").qposadr[0] for n in self._obj_names}
        self._obj_dadr = {n: self.model.joint(f"{n}_free").dofadr[0] for n in self._obj_names}
        self._fixture_names = [f.name for f in self.layout.fixtures]
        self._renderer: mujoco.Renderer | None = None
        self.q_cmd = np.asarray(arm.start_q, dtype=float).copy()
        self.facts: dict = {}
        self._fixture_xy: dict[str, np.ndarray] = {}
        self._steps = 0
        self._reached: str = ""

        obs = {}
        if (pixels := self._pixels_space()) is not None:
            obs["pixels"] = pixels
        obs["agent_pos"] = spaces.Box(-np.inf, np.inf, (self.embodiment.state_dim,), np.float32)
        n_env = self.layout.environment_state_dim
        obs["environment_state"] = spaces.Box(-np.inf, np.inf, (n_env,), np.float32)
        self.observation_space = spaces.Dict(obs)
        low, high = arm.action_bounds(self)
        self.action_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

    # -- state access, in the robot's units ----------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        """Measured arm joints."""
        return self.embodiment.joints_from_rad(self.data.qpos[self._arm_qadr])

    @property
    def gripper(self) -> float:
        """Measured gripper, in the embodiment's range (0 = open)."""
        return self.arm.gripper_reading(self)

    @property
    def tcp_pos(self) -> np.ndarray:
        """The arm's TCP (its ``tcp_site``: the point an expert puts on an object), m, base frame."""
        return self.data.site_xpos[self._tcp_site].copy()

    @property
    def tcp_rot(self) -> np.ndarray:
        return self.data.site_xmat[self._tcp_site].reshape(3, 3).copy()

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
        self.arm.hold_posture(self, self.arm.start_posture(self, options))
        mujoco.mj_forward(self.model, self.data)
        for _ in range(self.arm.reset_settle_steps):  # objects settle on the table, the arm held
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
        self.arm.command(self, action)
        for _ in range(self.arm.substeps):
            mujoco.mj_step(self.model, self.data)
        self._steps += 1
        self._update_reached()
        info = self._info()
        terminated = bool(info["is_success"] or info["failed"])
        truncated = self._steps >= self._max_episode_steps
        return self._observe(), float(info["is_success"]), terminated, truncated, info

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        a = self._obj_qadr[name]
        return self.data.qpos[a : a + 3].copy(), self.data.qpos[a + 3 : a + 7].copy()

    def objects(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {n: self.object_pose(n) for n in self._obj_names}

    @property
    def fixtures(self) -> dict[str, np.ndarray]:
        return dict(self._fixture_xy)

    # -- verdicts ----------------------------------------------------------------------------
    def _update_reached(self) -> None:
        if self._reached:
            return
        tcp = self.tcp_pos
        if tcp[2] > self.reach_height:
            return
        best, best_d = "", self.reach_radius
        for n in self._obj_names:
            d = np.linalg.norm(self.object_pose(n)[0][:2] - tcp[:2])
            if d < best_d:
                best, best_d = n, d
        self._reached = best

    def evaluate(self) -> dict[str, Any]:
        """The task's verdict on the current state (what ``step`` returns as ``info``)."""
        return self._info()

    def _info(self) -> dict[str, Any]:
        res = self.task.evaluate(self.objects(), self._fixture_xy, self.facts)
        res["reached"] = self._reached
        res["task"] = self.task_name
        for k, v in self.facts.items():
            if isinstance(v, str):
                res[k] = v
        return res

    def _pixels_space(self) -> spaces.Dict | None:
        """The observation's ``pixels`` space: the cameras, else the video frame, else none."""
        if self.cameras:
            h, w = self.image_hw
            return spaces.Dict({c: spaces.Box(0, 255, (h, w, 3), np.uint8) for c in self.cameras})
        if self.video_size:
            v = self.video_size
            return spaces.Dict({VIDEO_CAMERA: spaces.Box(0, 255, (v, v, 3), np.uint8)})
        return None

    def _obs(self) -> dict[str, Any]:
        obs: dict[str, Any] = {}
        if self.cameras:
            obs["pixels"] = {c: self.render_camera(c) for c in self.cameras}
        elif self.video_size:
            obs["pixels"] = {VIDEO_CAMERA: self._render_scene((self.video_size, self.video_size))}
        obs["agent_pos"] = np.r_[self.q, self.gripper].astype(np.float32)
        env = [np.r_[p, qt] for p, qt in (self.object_pose(n) for n in self._obj_names)]
        env += [self._fixture_xy[f] for f in self._fixture_names]
        obs["environment_state"] = np.concatenate(env).astype(np.float32)
        return obs

    def _observe(self) -> dict[str, Any]:
        """The observation ``reset`` and ``step`` return, published when ``publish_to_bus``."""
        obs = self._obs()
        if self.publish_to_bus:
            self._published += 1
            BUS.publish(
                {},
                tick=self._published,
                embodiment=self.embodiment.name,
                env=self,
                is_success=bool(self.evaluate()["is_success"]),
                environment_state=obs["environment_state"],
                task=self.task_description,
            )
        return obs

    # -- rendering ---------------------------------------------------------------------------
    def render_camera(self, camera: str) -> np.ndarray:
        if self._renderer is None:
            h, w = self.image_hw
            self._renderer = mujoco.Renderer(self.model, height=h, width=w)
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render().copy()

    def render(self):
        """The scene camera, at ``view_size`` (h, w) when set (a picture for people, apart from the
        policy's camera size), else at the observation's size."""
        return self._render_scene(self.view_size)

    def _render_scene(self, view: tuple[int, int] | None) -> np.ndarray:
        if view is None or tuple(view) == tuple(self.image_hw):
            return self.render_camera(self.scene_camera)
        viewer = self._viewer
        if viewer is None or (viewer.height, viewer.width) != tuple(view):
            if viewer is not None:
                viewer.close()
            vis = self.model.vis.global_  # the scene was built with a framebuffer for its own cameras
            vis.offheight, vis.offwidth = max(vis.offheight, view[0]), max(vis.offwidth, view[1])
            viewer = self._viewer = mujoco.Renderer(self.model, height=view[0], width=view[1])
        viewer.update_scene(self.data, camera=self.scene_camera)
        return viewer.render().copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
