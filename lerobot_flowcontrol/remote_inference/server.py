"""``SteeringRunner``: LeRobot's ``PolicyRunner`` behind the wire contract of a steering robot, and
the ``lerobot-policy-server`` loop that serves it."""

from __future__ import annotations

import logging
import signal
from dataclasses import dataclass, replace

import numpy as np
import torch
from lerobot import __version__ as lerobot_version
from lerobot.inference import ExecutionMode, FeatureSpec, ObservationSnapshot, PolicyRunner
from lerobot.remote_inference import (
    PROTOCOL_VERSION,
    PolicyServer,
    ServerConfig,
    SessionWorker,
    load_deployment,
)
from lerobot.transport import ZenohTransport
from lerobot.utils.constants import OBS_STATE

from lerobot_flowcontrol.core.errors import InvalidInputError, SteeringUnavailableError
from lerobot_flowcontrol.policies.steerable import FlowSteeringMixin
from lerobot_flowcontrol.teleop import remote_steering

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class WireContract:
    """What a steering robot sends and receives, next to what the policy takes.

    ``features`` / ``action_feature``: declared to the robot (LeRobot's client checks them exactly).
    ``observation.state`` carries the policy's state, then the ``riders`` (other tensor features
    of the policy, such as ``observation.environment_state``, which ``lerobot-rollout`` cannot send
    as features of their own), then the steering components; the action gains ``steer.epoch``.
    """

    features: tuple[FeatureSpec, ...]
    action_feature: FeatureSpec
    state_width: int
    riders: tuple[tuple[str, int], ...]  # (feature name, width), in order
    action_dim: int
    horizon: int


def wire_contract(policy_features, action_feature: FeatureSpec, horizon: int) -> WireContract:
    """The steering robot's contract for a policy whose own (LeRobot) contract is ``policy_features``."""
    state = next((f for f in policy_features if f.name == OBS_STATE), None)
    if state is None or len(state.shape) != 1 or len(state.names) != state.shape[0]:
        raise InvalidInputError(
            "a steering deployment needs observation.state declared with its component names (the robot's "
            'joint features), e.g. {"name": "observation.state", "shape": [8], "names": ["joint1.pos", ...]}'
        )
    if not action_feature.names:
        raise InvalidInputError(
            "a steering deployment needs action_feature declared with its component names"
        )
    riders = tuple(
        (f.name, f.shape[0]) for f in policy_features if f.kind == "tensor" and f.name != OBS_STATE
    )
    if any(len(f.shape) != 1 for f in policy_features if f.kind == "tensor"):
        raise InvalidInputError("the robot can send only one-dimensional tensor features next to its images")
    names = [
        *state.names,
        *(n for name, width in riders for n in remote_steering.rider_names(name, width)),
        *remote_steering.steer_names(action_feature.names, horizon),
    ]
    wire_state = replace(state, shape=(len(names),), names=tuple(names))
    features = tuple(
        wire_state if f.name == OBS_STATE else f for f in policy_features if f.name not in dict(riders)
    )
    action = replace(
        action_feature,
        shape=(action_feature.shape[0] + 1,),
        names=(*action_feature.names, remote_steering.EPOCH),
    )
    return WireContract(features, action, state.shape[0], riders, action_feature.shape[0], horizon)


class SteeringRunner:
    """LeRobot's ``PolicyRunner`` for the wire: each observation's steering components become the
    policy's held input for that one chunk (``set_steering``), and every action of the chunk is
    tagged with the observation's key epoch.

    The session worker calls ``capabilities``, ``predict``, ``query`` and ``reset``, as it does on a
    ``PolicyRunner``; the wrapped runner sees exactly the policy's own features.
    """

    def __init__(self, runner: PolicyRunner, contract: WireContract) -> None:
        if not isinstance(runner.policy, FlowSteeringMixin):
            raise SteeringUnavailableError(
                f"a {runner.policy.config.type!r} policy cannot be steered: convert it with "
                "`lerobot-flowcontrol convert` and serve its *_fc checkpoint"
            )
        if any(mode is not ExecutionMode.CHUNK for mode in runner.capabilities.modes):
            raise InvalidInputError(
                "a steering deployment serves plain chunks only: set execution.supported_modes to [chunk]"
            )
        self.runner = runner
        self.contract = contract
        self.policy = runner.policy

    @property
    def capabilities(self):
        # Plain chunks never travel in model space, so the wire declares none: the client's
        # continuation is then checked against the wire action (with steer.epoch), not the model's.
        return replace(
            self.runner.capabilities,
            features=self.contract.features,
            action_feature=self.contract.action_feature,
            model_action_dim=None,
        )

    @property
    def language_processors(self):
        return self.runner.language_processors

    def split(
        self, observation: ObservationSnapshot
    ) -> tuple[ObservationSnapshot, remote_steering.RemoteSteering]:
        """The policy's own observation, and the steering it carried."""
        c = self.contract
        wire = np.asarray(observation.features[OBS_STATE], dtype=np.float32)
        features = {k: v for k, v in observation.features.items() if k != OBS_STATE}
        features[OBS_STATE] = wire[: c.state_width].copy()
        at = c.state_width
        for name, width in c.riders:
            features[name] = wire[at : at + width].copy()
            at += width
        steering = remote_steering.decode(wire[at:], c.action_dim, c.horizon)
        return replace(observation, features=features), steering

    def predict(self, observation: ObservationSnapshot, **kwargs):
        inner, steering = self.split(observation)
        for name in ("model_continuation", "canonical_continuation"):
            # Plain chunks do not read them; the policy's own width is what a runner checks.
            kwargs[name] = None
        if steering.active:
            self.policy.set_steering(
                torch.from_numpy(steering.action), dims=steering.dims, level=steering.level
            )
        try:
            chunk = self.runner.predict(inner, **kwargs)
        finally:
            if steering.active:
                self.policy.clear_steering()
        actions = chunk.canonical_actions
        epoch = torch.full((actions.shape[0], 1), steering.epoch, dtype=actions.dtype)
        return replace(chunk, canonical_actions=torch.cat([actions, epoch], dim=1))

    def query(self, observation: ObservationSnapshot, **kwargs) -> str:
        return self.runner.query(self.split(observation)[0], **kwargs)

    def reset(self, *, full: bool = True) -> None:
        self.runner.reset(full=full)


def load_steering_deployment(cfg: ServerConfig) -> tuple[SteeringRunner, str]:
    """LeRobot's ``load_deployment`` (checkpoint, processors, warmup on the policy's own features),
    wrapped for a steering robot."""
    runner, identity = load_deployment(cfg)
    horizon = int(runner.policy.steering_config.tau) if isinstance(runner.policy, FlowSteeringMixin) else 1
    contract = wire_contract(tuple(cfg.features), cfg.action_feature, horizon)
    return SteeringRunner(runner, contract), identity


def serve(cfg: ServerConfig) -> None:
    """``lerobot-policy-server``'s loop around the steering runner."""
    from lerobot.utils.utils import init_logging

    init_logging(console_level=cfg.log_level)
    # lerobot-policy-server's own loop (lerobot/scripts/lerobot_policy_server.py), which builds its
    # runner itself and has no seam for another one: the same steps around the steering runner.
    logger.info(
        "Policy server lerobot_version=%s protocol=%s (flow control); deployment=%s model=%s device=%s "
        "listening on %s",
        lerobot_version,
        PROTOCOL_VERSION,
        cfg.deployment,
        cfg.model.repo_or_path,
        cfg.model.device,
        ", ".join(cfg.zenoh.listen_endpoints) or "-",
    )
    runner, identity = load_steering_deployment(cfg)
    worker = SessionWorker(
        runner,
        deployment=cfg.deployment,
        artifact_identity=identity,
        semantics=cfg.semantics,
        action_deadline_s=cfg.execution.action_deadline_s,
        language_deadline_s=cfg.language.deadline_s,
        idle_timeout_s=cfg.execution.idle_timeout_s,
        max_input_chars=cfg.language.max_input_chars,
        max_output_chars=cfg.language.max_output_chars,
    )
    server = PolicyServer(worker, ZenohTransport(cfg.zenoh))
    c = runner.contract
    # What the robot must declare, in words: a mismatch is otherwise only the client's "field differs".
    logger.info(
        "flow control: steering deployment %s: a robot sends observation.state of %d components (%d state, "
        "%d riding: %s, %d steering for tau=%d) and actions with steer.epoch; use --robot.type=flowcontrol_tap "
        "--robot.key_source=... --robot.steer_horizon=%d%s",
        cfg.deployment,
        c.features[[f.name for f in c.features].index(OBS_STATE)].shape[0],
        c.state_width,
        sum(w for _, w in c.riders),
        [n for n, _ in c.riders] or "none",
        len(remote_steering.steer_names(c.action_feature.names[:-1], c.horizon)),
        c.horizon,
        c.horizon,
        " --robot.environment_state=true" if c.riders else "",
    )
    previous = {
        sig: signal.signal(sig, lambda signum, _: server.stop(reason=signal.Signals(signum).name))
        for sig in (signal.SIGTERM, signal.SIGINT)
    }
    try:
        server.serve()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(args: list[str]) -> None:
    """Parse ``lerobot-policy-server``'s flags and serve: ``--config_path=FILE`` (a ``ServerConfig``),
    or ``--policy.path=CHECKPOINT``, whose config the plugin declares from the checkpoint and its
    embodiment (:func:`~lerobot_flowcontrol.remote_inference.config.server_config`); either takes
    ``ServerConfig``'s flags as overrides (``--deployment``, ``--model.device``,
    ``--zenoh.listen_endpoints``, ...)."""
    import tempfile

    import draccus
    from lerobot.configs.parser import filter_arg, parse_arg

    from .config import DEFAULT_DEPLOYMENT, write_server_config

    config_path = parse_arg("config_path", args)
    if config_path:
        args = filter_arg("config_path", args)
    policy_path = parse_arg("policy.path", args)
    if policy_path:
        if config_path:
            raise InvalidInputError("give --config_path or --policy.path, not both")
        args = filter_arg("policy.path", args)
        with tempfile.TemporaryDirectory() as tmp:
            path = write_server_config(policy_path, f"{tmp}/server.json", deployment=DEFAULT_DEPLOYMENT)
            cfg = draccus.parse(config_class=ServerConfig, config_path=str(path), args=args)
    else:
        cfg = draccus.parse(config_class=ServerConfig, config_path=config_path, args=args)
    serve(cfg)
