"""The ``flowcontrol_keyboard`` teleoperator: runs a steered policy inside ``lerobot-record``.

Each ``get_action()``: read the latest observation from the observation bus (published by
``flowcontrol_panda_sim`` or the ``flowcontrol_tap`` wrapper), poll the key source once, turn the
held keys into a user action through IK, hand it to the policy (which drops its queued open-loop
actions when the input changed) and return the policy's action, so the dataset records exactly
what the robot executed. Latency from a key press to the first steered action: at most one
control period (the key is seen at the next tick) plus one chunk inference.

Per tick it also logs the steering input and the sim's success flag; on ``disconnect()`` (which
``lerobot-record`` calls after finalising the dataset, also after Ctrl-C) they are attached to the
dataset as ``steer.*`` and ``next.success`` features plus ``meta/flowcontrol_episodes.jsonl``.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import torch
from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_flowcontrol.bus import NeedsNoCalibration, BUS, watch_record_phases
from lerobot_flowcontrol.keyboard import KeyboardSteering, KeyboardSteeringConfig, KeySourceUnavailable, make_key_source
from lerobot_flowcontrol.recording import SteerLog, attach_steering_log, dataset_root_from_argv, strip_steering_features

from .config_flowcontrol_keyboard import FlowControlKeyboardConfig

DROID_ACTION_NAMES = [f"joint{i}.vel" for i in range(1, 8)] + ["gripper.pos"]


class NoObservationError(RuntimeError):
    pass


class FlowControlKeyboard(NeedsNoCalibration, Teleoperator):
    config_class = FlowControlKeyboardConfig
    name = "flowcontrol_keyboard"

    def __init__(self, config: FlowControlKeyboardConfig):
        super().__init__(config)
        self.config = config
        self.policy = None
        self.source = None
        self.log = SteerLog()
        self._connected = False
        self._phases = watch_record_phases()
        self._seen_starts = 0
        self.dataset_root = config.dataset_root or dataset_root_from_argv()
        # lerobot-record checks a resumed dataset's features against the robot's before anything
        # connects: take our added features off now; they are re-attached from the log on exit.
        if self.dataset_root:
            strip_steering_features(self.dataset_root)

    @property
    def action_features(self) -> dict:
        return {n: float for n in DROID_ACTION_NAMES}

    @property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self, calibrate: bool = True) -> None:
        from lerobot.configs import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        from lerobot_flowcontrol.policies.steerable import FlowSteeringMixin

        cfg = PreTrainedConfig.from_pretrained(self.config.policy_path)
        cfg.device = self.config.device
        policy = get_policy_class(cfg.type).from_pretrained(self.config.policy_path, config=cfg)
        if not isinstance(policy, FlowSteeringMixin):
            raise ValueError(
                f"{self.config.policy_path} is a '{cfg.type}' policy, which cannot be steered; convert it "
                "with `lerobot-flowcontrol convert SRC DST` and pass DST as --teleop.policy_path"
            )
        torch.manual_seed(self.config.seed)
        self.policy = policy.eval()
        self.pre, self.post = make_pre_post_processors(
            cfg, pretrained_path=self.config.policy_path,
            preprocessor_overrides={"device_processor": {"device": self.config.device}})
        self.steering = KeyboardSteering(KeyboardSteeringConfig(speed=self.config.speed, action_space=self.config.action_space))
        self.source = make_key_source(self.config.key_source, fps=15.0, keymap=self.config.keymap)
        try:
            self.source.start()
        except KeySourceUnavailable as e:
            # A clear message, not a traceback: nothing has been recorded yet.
            raise SystemExit(f"flowcontrol_keyboard: {e}") from None
        self.policy.reset()
        self._seen_starts = self._phases.episode_starts
        self._connected = True

    def _batch(self, obs: dict[str, Any], names: list[str], task: str) -> dict[str, Any]:
        feats = self.policy.config.input_features
        batch: dict[str, Any] = {"task": [task]}
        floats = [k for k, v in obs.items() if not isinstance(v, np.ndarray) or v.ndim == 0]
        for key, ft in feats.items():
            if key.startswith("observation.images."):
                cam = key.removeprefix("observation.images.")
                if cam not in obs:
                    raise KeyError(f"the policy needs camera '{cam}' but the robot observation has {sorted(obs)}")
                img = torch.from_numpy(np.ascontiguousarray(obs[cam])).permute(2, 0, 1).float() / 255.0
                batch[key] = img[None]
            elif key == "observation.state":
                state = np.array([float(obs[k]) for k in floats], dtype=np.float32)
                if state.shape[0] != ft.shape[0]:
                    raise ValueError(f"the policy expects a {ft.shape[0]}-D state; the robot gives {state.shape[0]} floats {floats}")
                batch[key] = torch.from_numpy(state)[None]
        return batch

    def get_action(self) -> dict[str, float]:
        pub = BUS.latest()
        if pub is None:
            raise NoObservationError(
                "flowcontrol_keyboard has no observation to act on: use --robot.type=flowcontrol_panda_sim, "
                "or wrap your robot: --robot.type=flowcontrol_tap --robot.robot.type=<your robot> ..."
            )
        obs = pub.observation
        if self._phases.episode_starts > self._seen_starts:
            # A new lerobot-record episode: scripted keys restart, the policy's queue is dropped.
            self._seen_starts = self._phases.episode_starts
            if hasattr(self.source, "reset_clock"):
                self.source.reset_clock()
            self.policy.reset()
        keys = self.source.poll()
        floats = [k for k, v in obs.items() if not isinstance(v, np.ndarray) or v.ndim == 0]
        q = np.asarray(pub.extras.get("q", [obs[k] for k in floats[:7]]), dtype=float)
        gripper = float(pub.extras.get("gripper", obs.get("gripper.pos", 0.0)))
        tau = max(1, self.policy.config.steering.tau)
        inp = self.steering.user_action(q, gripper, keys, horizon=tau)
        if inp is None:
            self.policy.clear_steering()
        else:
            self.policy.set_steering(torch.from_numpy(inp.action), dims=inp.dims, signature=inp.signature)
        task = self.config.task if self.config.task is not None else pub.extras.get("task", "")
        with torch.no_grad():
            batch = self.pre(self._batch(obs, floats, task))
            action = self.post(self.policy.select_action(batch))
        a = action.squeeze(0).cpu().numpy().astype(float)
        names = pub.extras.get("action_names") or DROID_ACTION_NAMES
        if len(names) != a.shape[0]:
            raise ValueError(f"the policy outputs {a.shape[0]} action dims but the robot takes {len(names)}: {names}")
        state = np.array([float(obs[k]) for k in floats], dtype=np.float32)
        self.log.append(state=state, keys=keys, cartesian=None if inp is None else inp.cartesian,
                        user_action=None if inp is None else inp.action[0], is_success=bool(pub.extras.get("is_success", False)),
                        trial=int(pub.extras.get("trial", -1)))
        return {n: float(v) for n, v in zip(names, a)}

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        pass

    def disconnect(self) -> None:
        if self.source is not None:
            self.source.stop()
        self._connected = False
        if self.dataset_root:
            try:
                report = attach_steering_log(self.dataset_root, self.log)
                logging.info(f"flowcontrol: attached steering log and labels to {self.dataset_root}: {report}")
                print(f"flowcontrol: steering features and success labels attached to {self.dataset_root} ({report})")
            except FileNotFoundError:
                logging.warning(f"flowcontrol: no dataset at {self.dataset_root}; steering log not attached")
        else:
            logging.warning("flowcontrol: dataset root unknown (pass --teleop.dataset_root); steering log not attached")
