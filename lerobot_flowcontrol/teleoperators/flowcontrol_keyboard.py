"""The ``flowcontrol_keyboard`` teleoperator: runs a steered policy inside ``lerobot-record``.

Each ``get_action()``: read the latest observation from the observation bus (published by
``flowcontrol_panda_sim`` or the ``flowcontrol_tap`` wrapper) and run the policy on it; the policy
polls its steering source (:class:`~lerobot_flowcontrol.teleop.policy_source.KeyboardPolicySource`,
the same one ``--policy.key_source`` uses) once, turns the held keys into a user action through
IK, drops its queued open-loop actions when the keys changed, and the teleop returns its action, so the dataset records exactly
what the robot executed. Latency from a key press to the first steered action: at most one
control period (the key is seen at the next tick) plus one chunk inference.

Per tick it also logs the steering input and the sim's success flag; on ``disconnect()`` (which
``lerobot-record`` calls after finalising the dataset, also after Ctrl-C) they are attached to the
dataset as ``steer.*`` and ``next.success`` features plus ``meta/flowcontrol_episodes.jsonl``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch
from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.utils.constants import OBS_STATE

from lerobot_flowcontrol.core.errors import (
    EmbodimentMismatchError,
    FlowControlError,
    InvalidInputError,
    MissingInputError,
)
from lerobot_flowcontrol.data.steer_log import TELEOP, SteerRecorder, observation_scalars
from lerobot_flowcontrol.embodiment import DEFAULT_EMBODIMENT, get_embodiment
from lerobot_flowcontrol.policies.common import policy_action_space_for
from lerobot_flowcontrol.policies.steerable import FlowSteeringMixin
from lerobot_flowcontrol.teleop.bus import BUS
from lerobot_flowcontrol.teleop.control_rate import check_control_rate
from lerobot_flowcontrol.teleop.keys import KeySourceUnavailable
from lerobot_flowcontrol.teleop.no_calibration import NeedsNoCalibration
from lerobot_flowcontrol.teleop.policy_source import KeyboardPolicySource
from lerobot_flowcontrol.teleop.record_phases import watch_record_phases

from .config_flowcontrol_keyboard import FlowControlKeyboardConfig


class NoObservationError(FlowControlError, RuntimeError):
    pass


def _saved_policy_field(policy_path: str, name: str, default):
    cfg = Path(policy_path) / "config.json"
    return json.loads(cfg.read_text()).get(name, default) if cfg.is_file() else default


def policy_embodiment(policy_path: str):
    """The embodiment a checkpoint acts for, read from its config.json (before anything loads)."""
    return get_embodiment(_saved_policy_field(policy_path, "embodiment", DEFAULT_EMBODIMENT))


def policy_action_space(policy_path: str, asked: str | None = None) -> str:
    """The action space a checkpoint acts in (its saved ``keyboard_action_space``, else its
    embodiment's first); ``asked`` (``--teleop.action_space``) must agree with a saved one."""
    saved = _saved_policy_field(policy_path, "keyboard_action_space", None)
    if asked is not None and saved is not None and asked != saved:
        raise EmbodimentMismatchError(
            f"--teleop.action_space={asked}, but {policy_path} acts in {saved}: leave the flag out"
        )
    config = SimpleNamespace(
        keyboard_action_space=asked or saved,
        output_features=_saved_policy_field(policy_path, "output_features", {}),
    )
    return policy_action_space_for(policy_embodiment(policy_path), config)


class FlowControlKeyboard(NeedsNoCalibration, Teleoperator):
    config_class = FlowControlKeyboardConfig
    name = "flowcontrol_keyboard"

    def __init__(self, config: FlowControlKeyboardConfig):
        super().__init__(config)
        self.config = config
        self.policy = None
        self.keyboard: KeyboardPolicySource | None = None
        self.embodiment = policy_embodiment(config.policy_path)
        self.layout = self.embodiment.action_layout(
            policy_action_space(config.policy_path, config.action_space)
        )
        self._connected = False
        self._checked_names: list[str] | None = None
        self._phases = watch_record_phases()
        self._seen_starts = 0
        # The teleop's log wins over the robot's: it sees the keys it acted on.
        self.recorder = SteerRecorder(self.layout.dim, config.dataset_root, priority=TELEOP)
        self.dataset_root = self.recorder.root

    @property
    def action_features(self) -> dict:
        return dict.fromkeys(self.layout.names, float)

    @property
    def action_space(self) -> str:
        return self.layout.space

    @property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self, calibrate: bool = True) -> None:
        from lerobot.configs import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        # Before the policy loads: a wrong rate is an error now, not a badly acting policy later.
        check_control_rate(
            self.embodiment, dataset_root=self.dataset_root, what=f"the policy {self.config.policy_path}"
        )
        cfg = PreTrainedConfig.from_pretrained(self.config.policy_path)
        cfg.device = self.config.device
        policy = get_policy_class(cfg.type).from_pretrained(self.config.policy_path, config=cfg)
        if not isinstance(policy, FlowSteeringMixin):
            raise InvalidInputError(
                f"{self.config.policy_path} is a '{cfg.type}' policy, which cannot be steered; convert it "
                "with `lerobot-flowcontrol convert SRC DST` and pass DST as --teleop.policy_path"
            )
        torch.manual_seed(self.config.seed)
        self.policy = policy.eval()
        self.pre, self.post = make_pre_post_processors(
            cfg,
            pretrained_path=self.config.policy_path,
            preprocessor_overrides={"device_processor": {"device": self.config.device}},
        )
        emb = self.embodiment
        if self.policy.action_dim != self.layout.dim:
            raise EmbodimentMismatchError(
                f"{self.config.policy_path} outputs {self.policy.action_dim} action dims, but it acts for the "
                f"{emb.name} embodiment in {self.action_space}, whose action has {self.layout.dim} "
                f"({list(self.layout.names)}): set the policy's embodiment and keyboard_action_space to "
                "what it was trained on"
            )
        try:
            self.keyboard = KeyboardPolicySource.build(
                emb,
                self.config.key_source,
                keymap=self.config.keymap,
                speed=self.config.speed,
                action_space=self.action_space,
                horizon=self.policy.config.steering.tau,
                escalation=self.policy.config.steering.escalation,
            )
        except KeySourceUnavailable as e:
            # A clear message, not a traceback: nothing has been recorded yet.
            raise SystemExit(f"flowcontrol_keyboard: {e}") from None
        # The policy polls the keys itself, once per tick, and re-plans when they change.
        self.policy.steering_source = self.keyboard
        self.policy.reset()
        self._seen_starts = self._phases.episode_starts
        self._connected = True

    def _batch(
        self, obs: dict[str, Any], state: np.ndarray, task: str, extras: dict | None = None
    ) -> dict[str, Any]:
        batch: dict[str, Any] = {"task": [task]}
        for key, ft in self.policy.config.input_features.items():
            if key.startswith("observation.images."):
                cam = key.removeprefix("observation.images.")
                if cam not in obs:
                    raise MissingInputError(
                        f"the policy needs camera '{cam}' but the robot observation has {sorted(obs)}"
                    )
                img = torch.from_numpy(np.ascontiguousarray(obs[cam])).permute(2, 0, 1).float() / 255.0
                batch[key] = img[None]
            elif key == OBS_STATE:
                if state.shape[0] != ft.shape[0]:
                    raise InvalidInputError(
                        f"the policy expects a {ft.shape[0]}-D state; the robot gives {state.shape[0]} "
                        f"scalars {observation_scalars(obs)}"
                    )
                batch[key] = torch.from_numpy(state)[None]
            elif key == "observation.environment_state":
                env_state = (extras or {}).get("environment_state")
                if env_state is None:
                    raise MissingInputError(
                        "the policy needs observation.environment_state (object poses), which only the "
                        "simulated robots provide: use --robot.type=flowcontrol_panda_sim or flowcontrol_so101_sim "
                        "(directly or as the inner robot of flowcontrol_tap)"
                    )
                env_state = np.asarray(env_state, dtype=np.float32)
                if env_state.shape[0] != ft.shape[0]:
                    raise InvalidInputError(
                        f"the policy expects a {ft.shape[0]}-D environment_state; the sim gives "
                        f"{env_state.shape[0]} (was the policy trained on another task?)"
                    )
                batch[key] = torch.from_numpy(env_state)[None]
        return batch

    def get_action(self) -> dict[str, float]:
        pub = BUS.latest()
        if pub is None:
            raise NoObservationError(
                "flowcontrol_keyboard has no observation to act on: use --robot.type=flowcontrol_panda_sim, "
                'or wrap your robot: --robot.type=flowcontrol_tap --robot.inner=\'{"type": "<your robot>", ...}\''
            )
        obs = pub.observation
        robot_emb = pub.extras.get("embodiment")
        if robot_emb is not None and robot_emb != self.embodiment.name:
            # Before the first action: nothing moves for a policy trained on another robot.
            raise EmbodimentMismatchError(
                f"{self.config.policy_path} acts for the {self.embodiment.name} embodiment "
                f"({list(self.layout.names)}), but the robot is the {robot_emb}: "
                "use a policy trained on this robot"
            )
        robot_names = pub.extras.get("action_names")
        # Compared with the list checked last (equal every tick), not rebuilt into sets each tick.
        if robot_names is not None and robot_names != self._checked_names:
            if set(robot_names) != set(self.layout.names):
                raise EmbodimentMismatchError(
                    f"{self.config.policy_path} acts in {self.action_space} ({list(self.layout.names)}), but the "
                    f"robot takes {list(robot_names)}: give the robot the policy's action space "
                    f"(e.g. --robot.action_mode={self.action_space})"
                )
            self._checked_names = list(robot_names)
        if self._phases.episode_starts > self._seen_starts:
            # A new lerobot-record episode: the policy's queue is dropped, its scripted keys restart,
            # and its noise is seeded by the episode's index, so an episode's actions do not depend
            # on how many ticks the wall-clock reset phase before it ran.
            self._seen_starts = self._phases.episode_starts
            torch.manual_seed(self.config.seed + (self._phases.episode_index or 0))
            self.policy.reset()
        state = np.array([float(obs[k]) for k in observation_scalars(obs)], dtype=np.float32)
        task = self.config.task if self.config.task is not None else pub.extras.get("task", "")
        with torch.no_grad():
            batch = self.pre(self._batch(obs, state, task, pub.extras))
            action = self.post(self.policy.select_action(batch))
        a = action.squeeze(0).cpu().numpy().astype(float)
        names = list(self.layout.names)
        if len(names) != a.shape[0]:
            raise EmbodimentMismatchError(
                f"the policy outputs {a.shape[0]} action dims but the robot takes {len(names)}: {names}"
            )
        self.recorder.tick(obs, pub.extras, self.keyboard.last_keys, self.keyboard.last_input)
        return {n: float(v) for n, v in zip(names, a, strict=True)}

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        pass

    def disconnect(self) -> None:
        if self.keyboard is not None:
            self.keyboard.stop()
        self._connected = False
        if self.dataset_root:
            self.recorder.finish()
        else:
            logging.warning(
                "flowcontrol: dataset root unknown (pass --teleop.dataset_root); steering log not attached"
            )
