"""What the simulated envs share: free objects and fixtures read back, the "reached" test, the
observation dict, the success verdict and the cameras. A subclass builds ``model`` / ``data`` and
the address tables (``_obj_names``, ``_obj_qadr``, ``_fixture_names``), and gives ``q``,
``gripper`` and ``tcp_pos`` in its robot's units.

With ``publish_to_bus`` (``lerobot-eval`` sets it through the ``EnvConfig``) every observation is
also published on the observation bus, with the env itself, so a simulated operator in the same
process can watch the scene the policy acts in. The joint state is not published: under
``lerobot-eval`` the key source reads it from the policy's own observation.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_flowcontrol.teleop.bus import BUS

from .mujoco_gl import mujoco

#: The camera name of the video frame a camera-less observation carries (``video_size``).
VIDEO_CAMERA = "video"


class TabletopEnv(gym.Env):
    reach_height: float = 0.06  # TCP below this (m) over an object counts as "reached" it
    reach_radius: float = 0.035  # ... within this distance (xy) of the object's centre
    scene_camera: str = "scene"  # what ``render()`` shows
    publish_to_bus: bool = False
    _published: int = 0  # observations published: the key sources' tick (see teleop.bus)
    view_size: tuple[int, int] | None = None  # (h, w) of ``render()``'s picture; None: the cameras' size
    _viewer = None  # the renderer at ``view_size``
    # With no camera in the observation (``obs_images=False``): the scene camera at this height =
    # width as ``pixels[VIDEO_CAMERA]``, 0 for none. ``lerobot-eval`` (LeRobot 0.7) writes its episode
    # videos from the observation's first image, and stops on an env that has none.
    video_size: int = 0

    # -- state access ------------------------------------------------------------------------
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
