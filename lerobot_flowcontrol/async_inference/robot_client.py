"""``FlowControlRobotClient``: LeRobot's ``RobotClient`` with the person's keys read next to the robot."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from pprint import pformat
from queue import Queue

import numpy as np
from lerobot.async_inference.configs import RobotClientConfig
from lerobot.async_inference.robot_client import RobotClient
from lerobot.utils.constants import OBS_STATE

from lerobot_flowcontrol.core.errors import InvalidInputError
from lerobot_flowcontrol.data.steer_log import observation_scalars
from lerobot_flowcontrol.embodiment import get_embodiment
from lerobot_flowcontrol.policies.common import policy_action_space_for
from lerobot_flowcontrol.teleop.bus import BUS
from lerobot_flowcontrol.teleop.control_rate import require_control_rate
from lerobot_flowcontrol.teleop.policy_source import KeyboardPolicySource

from . import ENV_STATE_KEY, KEYS_ATTR, PLUGIN_POLICIES, STEER_KEY, keys_signature


@dataclass
class FlowControlRobotClientConfig(RobotClientConfig):
    """LeRobot's robot-client flags, plus the person's keys.

    Attributes:
        key_source: ``desktop`` | ``terminal`` | ``scripted:KEY@START-END,...`` | ``operator:SKILL``
            | ``auto``, as ``--policy.key_source``; None = no steering (LeRobot's client as it is).
        keymap / keyboard_speed / keyboard_action_space: as the ``flowcontrol_keyboard`` teleop.
        embodiment / tau: the robot the policy acts for and its steering horizon; None = read from
            ``pretrained_name_or_path/config.json`` (a local checkpoint), else required.
        duration_s: stop after this long (0: until Ctrl-C).
    """

    key_source: str | None = None
    keymap: str = "arrows"
    keyboard_speed: float | None = None
    keyboard_action_space: str | None = None
    embodiment: str | None = None
    tau: int | None = None
    duration_s: float = 0.0

    def steering_settings(self) -> tuple[str, int, str | None]:
        cfg_file = Path(self.pretrained_name_or_path) / "config.json"
        saved = None
        if cfg_file.is_file():
            from lerobot.configs import PreTrainedConfig

            saved = PreTrainedConfig.from_pretrained(cfg_file.parent)  # the type's defaults filled in
        embodiment = self.embodiment or getattr(saved, "embodiment", None)
        tau = self.tau if self.tau is not None else getattr(getattr(saved, "steering", None), "tau", None)
        if embodiment is None or tau is None:
            raise ValueError(
                f"--key_source needs the policy's embodiment and steering tau, and {cfg_file} is not here "
                "to read them from: pass --embodiment=NAME --tau=N"
            )
        space = self.keyboard_action_space or getattr(saved, "keyboard_action_space", None)
        if space is None and saved is not None:  # the one space of the policy's action width
            space = policy_action_space_for(get_embodiment(embodiment), saved)
        return embodiment, int(tau), space


class _SteeredRobot:
    """The client's robot, whose observations carry the steering input made from them to the server."""

    def __init__(self, robot, client: FlowControlRobotClient) -> None:
        self._robot, self._client = robot, client

    def __getattr__(self, name):
        return getattr(self._robot, name)

    def get_observation(self) -> dict:
        obs = self._robot.get_observation()
        pub = BUS.latest()
        env_state = None if pub is None else pub.extras.get("environment_state")
        # The IK runs on this observation, the one the server will see, not on an older one.
        entry = self._client.steer_entry(obs)
        if env_state is not None:
            obs[ENV_STATE_KEY] = np.asarray(env_state, dtype=np.float32)
        obs[STEER_KEY] = entry
        return obs


class FlowControlRobotClient(RobotClient):
    """Reads the keys once per control tick; a change of keys re-plans at once.

    ``latency`` records, per key change, the seconds from the tick the keys were read to the first
    executed action whose chunk was sampled for them (what ``scripts/bench_async_latency.py`` reports).
    """

    def __init__(self, config: FlowControlRobotClientConfig) -> None:
        self.source = None
        if config.key_source:
            # Checked before LeRobot's client connects the robot: nothing moves on a bad setting.
            if config.policy_type not in PLUGIN_POLICIES:
                raise InvalidInputError(
                    f"--key_source steers a flow-control policy, but --policy_type={config.policy_type}; use one "
                    f"of {', '.join(PLUGIN_POLICIES)} (convert a pi0 / pi0.5 with `lerobot-flowcontrol convert`)"
                )
            name, tau, space = config.steering_settings()
            emb = get_embodiment(name)
            require_control_rate(emb, config.fps, "--fps", "--fps")
            self.source = KeyboardPolicySource.build(
                emb,
                config.key_source,
                keymap=config.keymap,
                speed=config.keyboard_speed,
                action_space=space,
                horizon=tau,
            )
        super().__init__(config)
        self.keys: tuple[str, ...] = ()
        self.latency: list[float] = []
        self._changed_at: float | None = None
        # Held across a key change (clearing the queue) and across taking in a chunk (filtering it):
        # a chunk for the old keys must not land in the queue after it was cleared.
        self._keys_lock = threading.Lock()
        self.robot = _SteeredRobot(self.robot, self)

    def steer_entry(self, observation: dict) -> dict | None:
        """What travels with ``observation``: the user action of the keys last read, and the keys."""
        if self.source is None:
            return None
        state = np.array([float(observation[k]) for k in observation_scalars(observation)])
        inp = self.source.user_action({OBS_STATE: state})
        action = None if inp is None else np.asarray(inp.action).tolist()
        return {"action": action, "dims": [] if inp is None else list(inp.dims), "keys": list(self.keys)}

    def _read_keys(self) -> None:
        if self.source is None:
            return
        keys = keys_signature(self.source.read_keys().held)
        if keys != self.keys:
            with self._keys_lock:
                self.keys = keys
                self._changed_at = time.perf_counter()
                with self.action_queue_lock:
                    self.action_queue = Queue()  # the open-loop actions were made for other keys
            self.must_go.set()

    def _ready_to_send_observation(self) -> bool:
        self._read_keys()  # once per control tick: the control loop asks this every tick
        return super()._ready_to_send_observation()

    def _aggregate_action_queues(self, incoming_actions, aggregate_fn=None):
        if self.source is None:
            return super()._aggregate_action_queues(incoming_actions, aggregate_fn)
        with self._keys_lock:
            # A chunk sampled for other keys (in flight when they changed) is not executed.
            fresh = [a for a in incoming_actions if getattr(a, KEYS_ATTR, ()) == self.keys]
            super()._aggregate_action_queues(fresh, aggregate_fn)

    def control_loop_action(self, verbose: bool = False):
        performed = super().control_loop_action(verbose)
        if self._changed_at is not None:
            self.latency.append(time.perf_counter() - self._changed_at)
            self._changed_at = None
        return performed

    def stop(self) -> None:
        if self.source is not None:
            self.source.stop()
        super().stop()


def run_client(cfg: FlowControlRobotClientConfig) -> FlowControlRobotClient:
    """LeRobot's ``async_client`` with the flow-control client; returns it after it stopped."""
    logging.info(pformat(asdict(cfg)))
    client = FlowControlRobotClient(cfg)
    if not client.start():
        client.stop()
        raise SystemExit(
            f"robot-client: the policy server at {cfg.server_address} did not take the session (see the "
            "error above: not reachable, so start one with `lerobot-flowcontrol policy-server`, or it "
            "refused the policy)"
        )
    receiver = threading.Thread(target=client.receive_actions, daemon=True)
    receiver.start()
    if cfg.duration_s > 0:
        timer = threading.Timer(cfg.duration_s, client.shutdown_event.set)
        timer.daemon = True  # Ctrl-C does not wait for it
        timer.start()
    try:
        client.control_loop(task=cfg.task)
    finally:
        client.stop()
        receiver.join(timeout=5)
    if client.latency:
        lat = np.asarray(client.latency) * 1000
        print(
            f"flowcontrol robot client: key-to-action latency over {lat.size} key changes: "
            f"mean {lat.mean():.1f} ms, p95 {np.percentile(lat, 95):.1f} ms",
            flush=True,
        )
    return client
