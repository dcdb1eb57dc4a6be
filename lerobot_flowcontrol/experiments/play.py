"""``lerobot-flowcontrol play``: steer a shipped (or given) policy in the simulation from a web page.

The page (:mod:`lerobot_flowcontrol.web`) shows the scene and wrist cameras live, the keys held,
the steering settings (tau, K, mode, key speed and frame; changeable on the page), each steered
chunk's IC alignment, the episode time, success or failure when the task ends, and running
counts of which object was chosen with and without steering. Its real keydown / keyup events hold
a key exactly as long as the finger is down; ``r`` starts a new seeded episode, space pauses.

The keys go through the same path as every other key source: keys -> Cartesian velocity (in the
robot's base frame, or relative to the scene camera's view) -> IK (or the key's delta for an
``ee_delta`` policy) -> the policy's normaliser -> the initial condition of its flow.

``step_locked``: the sim advances one control tick per policy step, whatever the wall clock (no
real-time pacing): what the tests use on a shared CPU, asserting outcomes in simulation time.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from lerobot_flowcontrol.checkpoints import available_checkpoints, policy_path
from lerobot_flowcontrol.core.errors import InputNotFoundError, InvalidInputError
from lerobot_flowcontrol.sim.robots import SIM_ROBOTS, sim_robot
from lerobot_flowcontrol.teleop.keymaps import get_keymap, map_keys
from lerobot_flowcontrol.teleop.user_action import KeyboardSteering, KeyboardSteeringConfig
from lerobot_flowcontrol.web.server import SteeringPage

from .rollouts import load_policy, observation_batch, policy_env_kwargs, steer_with_keys

log = logging.getLogger(__name__)

KEY_FRAMES = ("base", "camera")
STEERING_MODES = ("set", "add")


@dataclass
class PlayConfig:
    """Options of ``lerobot-flowcontrol play`` (its ``--help`` says each)."""

    robot: str = "panda"
    task: str = "two_block"
    policy: str | None = None
    host: str = "127.0.0.1"
    port: int = 8765
    seed: int = 0
    step_locked: bool = False
    start_paused: bool = False
    image_size: int = 224
    next_episode_s: float = 3.0
    keymap: str = "arrows"
    device: str = "cpu"
    # Torch threads for the policy; None: torch's default. One is fastest for the shipped small
    # policies and leaves the other core to the browser and the page's server.
    threads: int | None = 1


def resolve_policy(policy: str | None, robot: str, task: str) -> str:
    """A shipped checkpoint's name or a path -> a checkpoint directory; None: the shipped
    checkpoint for the robot and task."""
    if policy is None:
        policy = task if robot == "panda" else f"{robot}_{task}"
        if policy not in available_checkpoints():
            raise InputNotFoundError(
                f"no shipped checkpoint for the {robot}'s {task} (shipped: {', '.join(available_checkpoints())}): "
                "pass --policy NAME_OR_PATH"
            )
    return policy_path(policy)


@dataclass
class EpisodeState:
    index: int = -1
    seed: int = 0
    step: int = 0
    steered_steps: int = 0
    result: str = "running"
    success: bool = False
    reached: str = ""
    ended_at: float | None = None


@dataclass
class PlayStats:
    counts_steered: dict[str, int] = field(default_factory=dict)
    counts_unsteered: dict[str, int] = field(default_factory=dict)
    latencies_ms: list[float] = field(default_factory=list)  # browser key-down -> first steered action sent


class PlaySession:
    """The simulation, the policy and the page, one control tick per :meth:`tick`."""

    def __init__(self, cfg: PlayConfig, page: SteeringPage | None = None) -> None:
        if cfg.robot not in SIM_ROBOTS:
            raise InvalidInputError(f"--robot must be one of {SIM_ROBOTS}, got {cfg.robot!r}")
        robot = sim_robot(cfg.robot)
        if cfg.task not in robot.task_names:
            raise InvalidInputError(
                f"the simulated {cfg.robot} has the tasks {robot.task_names}; got {cfg.task!r}"
            )
        self.cfg = cfg
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self.path = resolve_policy(cfg.policy, cfg.robot, cfg.task)
        self.policy, self.pre, self.post = load_policy(self.path, device=cfg.device)
        space = self.policy.action_layout.space
        env_kwargs = policy_env_kwargs(self.policy)
        # A policy with cameras sees them at its own size; the page then shows the scene camera
        # rendered at --image-size beside them.
        self.page_view = env_kwargs["obs_images"] and tuple(env_kwargs["image_size"]) != (cfg.image_size,) * 2
        if not env_kwargs["obs_images"]:
            env_kwargs = {"action_mode": space, "image_size": cfg.image_size}
        self.env = robot.make_env(cfg.task, **env_kwargs)
        if self.page_view:
            self.env.view_size = (cfg.image_size, cfg.image_size)
        self.embodiment = self.env.embodiment
        self.keymap = get_keymap(cfg.keymap)
        self.steering = KeyboardSteering(
            self.embodiment,
            KeyboardSteeringConfig(action_space=space, escalation=self.policy.config.steering.escalation),
        )
        self.key_frame = "base"
        self.page = page or SteeringPage(
            cfg.host, cfg.port, mode="play", title=f"flow control: {cfg.task}", keymap=self.keymap
        )
        self.paused = cfg.start_paused
        self.episode = EpisodeState()
        self.stats = PlayStats()
        self.alignment: float | None = None
        self._fresh: list[bool] = []
        self._obs = None
        self._observing = self.policy.observe_chunks(lambda b, a, steered: self._fresh.append(steered))

    # -- episodes -------------------------------------------------------------------------------
    def new_episode(self) -> None:
        ep = self.episode
        seed = self.cfg.seed + ep.index + 1
        self.episode = EpisodeState(index=ep.index + 1, seed=seed)
        self._obs, _ = self.env.reset(seed=seed)
        self.policy.reset()
        self.policy.clear_steering()
        self.steering.reset()
        torch.manual_seed(seed)
        self.alignment = None

    def _end_episode(self, info: dict) -> None:
        ep = self.episode
        ep.success = bool(info.get("is_success"))
        ep.reached = info.get("reached", "") or ""
        placed = info.get("placed", "") or ""
        ep.result = "success" if ep.success else ("failure" + (f": placed {placed}" if placed else ""))
        ep.ended_at = time.monotonic()
        counts = self.stats.counts_steered if ep.steered_steps else self.stats.counts_unsteered
        chosen = ep.reached.removeprefix("block_") or "none"
        counts[chosen] = counts.get(chosen, 0) + 1
        log.info(f"play: episode {ep.index} (seed {ep.seed}) {ep.result}, reached {chosen}")

    # -- the page's commands --------------------------------------------------------------------
    def _apply(self, cmd: dict) -> None:
        kind = cmd.get("command")
        if kind == "reset":
            self.new_episode()
        elif kind == "pause":
            self.paused = not self.paused
        elif kind == "settings":
            try:
                self._settings(cmd)
            except (InvalidInputError, TypeError, ValueError, OverflowError) as e:
                log.warning(f"play: ignored the page's settings {cmd}: {e}")

    def _settings(self, cmd: dict) -> None:
        st = self.policy.config.steering
        if "tau" in cmd:
            tau = int(cmd["tau"])
            if not 0 <= tau <= self.policy.config.chunk_size:
                raise InvalidInputError(f"tau must be 0..{self.policy.config.chunk_size}")
            st.tau = tau
        if "perturb_steps" in cmd:
            k = int(cmd["perturb_steps"])
            if not 0 <= k <= self.policy.num_flow_steps:
                raise InvalidInputError(f"K must be 0..{self.policy.num_flow_steps}")
            st.perturb_steps = k
        if "escalation" in cmd:
            if not isinstance(cmd["escalation"], bool):
                raise InvalidInputError("escalation must be true or false")
            st.escalation.enabled = cmd["escalation"]
            self.steering.reset()
        if "mode" in cmd:
            if cmd["mode"] not in STEERING_MODES:
                raise InvalidInputError(f"mode must be one of {STEERING_MODES}")
            st.mode = cmd["mode"]
        if "speed" in cmd:
            speed = float(cmd["speed"])
            if not 0.0 < speed <= 0.5:
                raise InvalidInputError("speed must be in (0, 0.5] m/s")
            self.steering.speed = speed
        if "key_frame" in cmd:
            if cmd["key_frame"] not in KEY_FRAMES:
                raise InvalidInputError(f"key_frame must be one of {KEY_FRAMES}")
            self.key_frame = cmd["key_frame"]
            self.steering.view_yaw = self.scene_camera_yaw() if self.key_frame == "camera" else 0.0

    def scene_camera_yaw(self) -> float:
        """The scene camera's viewing direction about the base z axis (forward = away from it)."""
        cam = self.env.model.camera(self.env.scene_camera).id
        fwd = -self.env.data.cam_xmat[cam].reshape(3, 3)[:, 2]
        return float(np.arctan2(fwd[1], fwd[0]))

    # -- the loop -------------------------------------------------------------------------------
    def tick(self) -> bool:
        """One control tick (or, paused / between episodes, one look at the page). Returns whether
        the sim advanced."""
        for cmd in self.page.take_commands():
            self._apply(cmd)
        ep = self.episode
        if ep.ended_at is not None:
            wait = self.cfg.next_episode_s
            if wait > 0 and time.monotonic() - ep.ended_at >= wait and not self.paused:
                self.new_episode()
            self._publish()
            return False
        if self.paused:
            self._publish()
            return False
        keys = map_keys(self.page.held_keys(), self.keymap)
        inp = steer_with_keys(self.policy, self.steering, self.env, keys)
        if inp is not None:
            ep.steered_steps += 1
        elif not keys.held:
            self.page.clear_keydown()  # a press that steered nothing: nothing to time
        self._fresh.clear()
        with torch.no_grad():
            action = self.post(self.policy.select_action(self.pre(observation_batch(self._obs, self.env))))
        if any(self._fresh):
            diag = self.policy.last_steering_diagnostics
            if diag is not None:
                self.alignment = float(diag.alignment.mean())
        self._obs, _, terminated, truncated, info = self.env.step(action.squeeze(0).numpy())
        if inp is not None:
            pressed = self.page.take_keydown()
            if pressed is not None:
                # The first steered action after a press is sent: the press's latency (the page's
                # clock is this machine's wall clock).
                self.stats.latencies_ms.append(time.time() * 1000.0 - pressed)
        ep.step += 1
        ep.reached = info.get("reached", "") or ""
        if terminated or truncated:
            self._end_episode(info)
        self._publish()
        return True

    def status(self) -> dict:
        ep, st = self.episode, self.policy.config.steering
        return {
            "episode": ep.index,
            "seed": ep.seed,
            "step": ep.step,
            "time_s": ep.step / self.env.control_hz,
            "result": ep.result,
            "success": ep.success,
            "reached": ep.reached.removeprefix("block_"),
            "steered_steps": ep.steered_steps,
            "alignment": self.alignment,
            "counts_steered": self.stats.counts_steered,
            "counts_unsteered": self.stats.counts_unsteered,
            "paused": self.paused,
            "tau": st.tau,
            "perturb_steps": st.perturb_steps,
            "escalation": st.escalation.enabled,
            "level": self.steering.level,
            "level_k": self.policy.steering_state.last_perturb_steps,
            "mode": st.mode,
            "speed": self.steering.speed,
            "key_frame": self.key_frame,
            "tcp_y": float(self.env.tcp_pos[1]),
            "latency_ms": self.stats.latencies_ms[-1] if self.stats.latencies_ms else None,
        }

    def _publish(self) -> None:
        pixels = self._obs.get("pixels", {}) if self._obs is not None else {}
        if self.page_view and self._obs is not None:
            pixels = {self.env.scene_camera: self.env.render()}
        self.page.publish(self.status(), pixels)

    def run(self, should_stop=lambda: False, max_episodes: int | None = None) -> PlayStats:
        """Serve the page and play until ``should_stop()`` (or Ctrl-C, or ``max_episodes`` ended)."""
        hz = self.env.control_hz
        self._observing.__enter__()
        try:
            self.new_episode()
            next_t = time.monotonic()
            while not should_stop():
                advanced = self.tick()
                ended = self.episode.ended_at is not None
                if max_episodes is not None and ended and self.episode.index + 1 >= max_episodes:
                    break
                if not advanced:
                    time.sleep(0.02)
                    next_t = time.monotonic()
                elif not self.cfg.step_locked:
                    next_t += 1.0 / hz
                    delay = next_t - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    else:
                        next_t = time.monotonic()  # behind: do not try to catch up
        finally:
            self._observing.__exit__(None, None, None)
            self.policy.clear_steering()
            # The renderer's GL context belongs to the thread that rendered: close it here.
            self.env.close()
        return self.stats

    def close(self) -> None:
        self.page.stop()
        self.env.close()  # a no-op after run(), which closes it in its own thread


def play(cfg: PlayConfig) -> PlayStats:
    session = PlaySession(cfg)
    session.page.start()
    print(
        f"flow control: open {session.page.url} to steer the {cfg.robot} ({cfg.task}); Ctrl-C stops",
        flush=True,
    )
    # Ctrl-C and SIGTERM end the loop between ticks. Installed explicitly: a process started in the
    # background by a shell inherits SIGINT ignored, and Python then raises no KeyboardInterrupt.
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return session.run(should_stop=stop.is_set)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        session.close()
