"""Processors of ``pi05_fc``: exactly pi0.5's, with a configurable tokenizer, and optionally more
than the robot state in pi0.5's state prompt (``--policy.prompt_state_features``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from lerobot.policies.pi05 import processor_pi05
from lerobot.policies.pi05.processor_pi05 import Pi05PrepareStateTokenizerProcessorStep
from lerobot.processor import NormalizerProcessorStep, ProcessorStepRegistry, TransitionKey
from lerobot.utils.constants import OBS_STATE

from lerobot_flowcontrol.core.errors import InvalidInputError, MissingInputError

from ..common import check_relative_positions_fit, relative_dim, tokenizer_override
from ..observation_sources import OBS_ENV_STATE, EnvironmentStateProcessorStep
from ..smallflow_fc.processor_smallflow_fc import OBS_RELATIVE, OBS_TCP, TCPPositionProcessorStep
from .configuration_pi05_fc import PI05FCConfig

# "Task: <words>, State: <one token per dim>;\nAction: " beside the state tokens, with room for the task.
_PROMPT_WORDS = 24
# The TCP in the prompt: metres per unit, so a table workspace spans the prompt's [-1, 1].
PROMPT_TCP_SCALE = 0.25


@ProcessorStepRegistry.register(name="flowcontrol_pi05_prompt_state")
@dataclass
class PromptStateProcessorStep(Pi05PrepareStateTokenizerProcessorStep):
    """pi0.5's state prompt from ``observation.state`` followed by ``extra_features``.

    Runs where pi0.5's own step runs, after the normaliser, so each feature enters the prompt in
    its normalised [-1, 1] range (give it a normalisation mode, e.g. ``ENV: QUANTILES``). The
    transition's ``observation.state`` leaves unchanged: the steering path and the datasets keep
    the robot's own state.
    """

    extra_features: list[str] = field(default_factory=list)

    def __call__(self, transition):
        obs = transition.get(TransitionKey.OBSERVATION) or {}
        missing = [k for k in (OBS_STATE, *self.extra_features) if k not in obs]
        if missing:
            raise MissingInputError(
                f"pi0.5's state prompt needs {missing} in the observation, which has {sorted(obs)}"
            )
        # Clamped: beyond the normaliser's range a value saturates in an end bin. pi0.5 writes -1
        # below -1, which a small tokenizer splits in two, shifting every later token.
        state = torch.cat([obs[OBS_STATE], *(obs[k] for k in self.extra_features)], dim=-1).clamp(-1, 1)
        out = super().__call__({**transition, TransitionKey.OBSERVATION: {**obs, OBS_STATE: state}})
        out[TransitionKey.OBSERVATION] = obs
        return out

    def get_config(self) -> dict:
        return {
            "max_state_dim": self.max_state_dim,
            "task_key": self.task_key,
            "extra_features": self.extra_features,
        }


def prompt_state_dim(config: PI05FCConfig) -> int | None:
    """Tokens the state prompt has (one per dim), or None while the features are not known."""
    feats = config.input_features or {}
    keys = (OBS_STATE, *config.prompt_state_features)
    if not all(k in feats for k in keys):
        return None
    return (
        sum(feats[k].shape[0] for k in keys)
        + (3 if config.tcp_features else 0)
        + relative_dim(config.relative_positions)
    )


def make_pi05_fc_pre_post_processors(config: PI05FCConfig, dataset_stats=None):
    with tokenizer_override(processor_pi05, config.tokenizer_name):
        pre, post = processor_pi05.make_pi05_pre_post_processors(config, dataset_stats=dataset_stats)
    extra = (
        list(config.prompt_state_features)
        + ([OBS_TCP] if config.tcp_features else [])
        + ([OBS_RELATIVE] if config.relative_positions else [])
    )
    if not extra:
        return pre, post
    unknown = [k for k in config.prompt_state_features if k not in (config.input_features or {})]
    if unknown:
        raise InvalidInputError(
            f"--policy.prompt_state_features names {unknown}, which are not inputs of the policy "
            f"{sorted(config.input_features or {})}"
        )
    check_relative_positions_fit(config.relative_positions, config.input_features)
    n = prompt_state_dim(config)
    if n is not None and n + _PROMPT_WORDS > config.tokenizer_max_length:
        raise InvalidInputError(
            f"the state prompt has {n} state tokens, which with the task does not fit "
            f"--policy.tokenizer_max_length={config.tokenizer_max_length}: raise it to at least {n + _PROMPT_WORDS}"
        )
    steps = []
    for s in pre.steps:
        if isinstance(s, NormalizerProcessorStep):
            if OBS_ENV_STATE in extra or config.relative_positions:  # for runners that cannot carry it
                steps.append(EnvironmentStateProcessorStep())  # (lerobot-rollout)
            if config.tcp_features:  # from the raw joints, so before the normaliser
                steps.append(
                    TCPPositionProcessorStep(
                        embodiment=config.embodiment,
                        scale=PROMPT_TCP_SCALE,
                        relative_positions=config.relative_positions,
                    )
                )
        if isinstance(s, Pi05PrepareStateTokenizerProcessorStep):
            s = PromptStateProcessorStep(
                max_state_dim=s.max_state_dim, task_key=s.task_key, extra_features=extra
            )
        steps.append(s)
    pre.steps = steps
    return pre, post
