"""``FlowControlPolicyServer``: LeRobot's ``PolicyServer`` that steers with the input each observation carries."""

from __future__ import annotations

import logging
from dataclasses import asdict
from pprint import pformat

import torch
from lerobot.async_inference.helpers import TimedObservation
from lerobot.async_inference.policy_server import PolicyServer

from lerobot_flowcontrol.core.errors import SteeringUnavailableError
from lerobot_flowcontrol.policies.observation_sources import (
    OBS_ENV_STATE,
    observation_source,
    register_observation_source,
)
from lerobot_flowcontrol.policies.steerable import FlowSteeringMixin

from . import ENV_STATE_KEY, KEYS_ATTR, STEER_KEY, keys_signature


def _steer(obs: TimedObservation) -> dict | None:
    return obs.get_observation().get(STEER_KEY)


def _keys(obs: TimedObservation | None) -> tuple[str, ...]:
    steer = None if obs is None else _steer(obs)
    return keys_signature(None if steer is None else steer["keys"])


class FlowControlPolicyServer(PolicyServer):
    """Steers the chunk of each observation with the user action the client sent along with it.

    An observation without a steering entry (or with ``None``) runs the policy unsteered, exactly as
    LeRobot's server does. The object poses a simulated robot gives (``observation.environment_state``
    of the state-only sim policies) come off the observation too, through the policies'
    observation-source seam.
    """

    def __init__(self, config) -> None:
        super().__init__(config)
        self._current: TimedObservation | None = None
        # In front of the source there was (the bus's): outside a chunk the server changes nothing.
        self._fallback = observation_source(OBS_ENV_STATE)
        register_observation_source(OBS_ENV_STATE, self._environment_state)

    def _environment_state(self):
        if self._current is not None:
            return self._current.get_observation().get(ENV_STATE_KEY)
        return None if self._fallback is None else self._fallback()

    def _obs_sanity_checks(self, obs: TimedObservation, previous_obs: TimedObservation) -> bool:
        # LeRobot skips an observation whose joints barely moved; a key change must get through.
        if _keys(obs) != _keys(previous_obs):
            with self._predicted_timesteps_lock:
                return obs.get_timestep() not in self._predicted_timesteps
        return super()._obs_sanity_checks(obs, previous_obs)

    def _predict_action_chunk(self, observation_t: TimedObservation):
        self._current = observation_t
        try:
            chunk = super()._predict_action_chunk(observation_t)
        finally:
            self._current = None
        keys = _keys(observation_t)
        for timed_action in chunk:
            setattr(timed_action, KEYS_ATTR, keys)
        return chunk

    def _get_action_chunk(self, observation: dict[str, torch.Tensor]) -> torch.Tensor:
        steer = None if self._current is None else _steer(self._current)
        if steer is None or steer["action"] is None:  # no key source, or no key that steers
            return super()._get_action_chunk(observation)
        if not isinstance(self.policy, FlowSteeringMixin):
            raise SteeringUnavailableError(
                f"the client sends steering input but the server runs a {self.policy_type!r} policy, which "
                "cannot be steered: convert it with `lerobot-flowcontrol convert` and pass its *_fc type"
            )
        chunk = self.policy.predict_action_chunk(
            observation,
            steer_action=torch.as_tensor(steer["action"], dtype=torch.float32),
            steer_dims=steer["dims"],
        )
        if chunk.ndim != 3:
            chunk = chunk.unsqueeze(0)
        return chunk[:, : self.actions_per_chunk, :]


def serve(cfg) -> None:
    """LeRobot's ``serve`` with the flow-control server (same flags: ``--host --port --fps ...``)."""
    from concurrent import futures

    import grpc
    from lerobot.transport import services_pb2_grpc  # type: ignore

    logging.info(pformat(asdict(cfg)))
    policy_server = FlowControlPolicyServer(cfg)
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
    services_pb2_grpc.add_AsyncInferenceServicer_to_server(policy_server, server)
    try:
        server.add_insecure_port(f"{cfg.host}:{cfg.port}")
    except RuntimeError as e:
        raise SystemExit(
            f"policy-server: cannot listen on {cfg.host}:{cfg.port} ({e}); choose a free port with --port"
        ) from None
    server.start()
    # One line a launcher can wait for (the tests do).
    print(f"flowcontrol policy server listening on {cfg.host}:{cfg.port}", flush=True)
    try:
        server.wait_for_termination()
    except KeyboardInterrupt:
        server.stop(grace=1)
