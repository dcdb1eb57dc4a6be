"""Config fields and processor plumbing shared by the ``*_fc`` policy types."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field

from lerobot_flowcontrol.core.config import SteeringConfig
from lerobot_flowcontrol.core.errors import EmbodimentMismatchError, InvalidInputError
from lerobot_flowcontrol.embodiment import DEFAULT_EMBODIMENT, get_embodiment

from .tokenizers import PACKAGED_TOKENIZER_PREFIX, packaged_tokenizer_step

PALIGEMMA_TOKENIZER = "google/paligemma-3b-pt-224"


@dataclass
class FlowControlFields:
    """Mixed into each ``*_fc`` config (after the parent config, so the parent's fields come first).

    Attributes:
        steering: how a user action becomes the flow's initial condition (``--policy.steering.*``).
        tokenizer_name: tokenizer the preprocessor loads; a local directory works offline. Only
            used when processors are built from scratch (a checkpoint's processors keep their own).
        replan_on_steering_change: drop the queued open-loop actions when the steering input
            changes, so the next action comes from a fresh steered chunk.
        check_weights_loaded: fail loudly in ``from_pretrained`` when any weight did not load
            (LeRobot's pi0/pi0.5 loaders print a warning and return a random model instead).
        key_source: steer from keys without the teleop (``lerobot-rollout``, ``lerobot-eval``):
            ``desktop`` | ``terminal`` | ``scripted:KEY@START-END,...`` | ``operator:SKILL`` | ``auto``;
            None = off. The joint state for IK comes from the observation bus when the plugin's
            robots publish it (``flowcontrol_*_sim``, ``flowcontrol_tap``), else from the
            policy's own ``observation.state``; a source with no joint state to read fails loudly.
        keymap / keyboard_speed: as the ``flowcontrol_keyboard`` teleop (None: the embodiment's key
            speed).
        keyboard_action_space: the action space the policy acts in, which is what the keys are
            turned into: ``joint_velocity`` | ``joint_position`` | ``ee_delta`` (LIBERO's 7-D
            end-effector deltas: no IK); None: the embodiment's first. Set it when training on
            another space; it is saved with the checkpoint.
        embodiment: the robot the policy acts for (``lerobot_flowcontrol.embodiment``): its action
            layout, default steered dims, kinematics and control rate. Checkpoints saved without
            this field act for the Panda, the layout of their 8-D DROID actions.
    """

    steering: SteeringConfig = field(default_factory=SteeringConfig)
    tokenizer_name: str = PALIGEMMA_TOKENIZER
    replan_on_steering_change: bool = True
    check_weights_loaded: bool = True
    key_source: str | None = None
    keymap: str = "arrows"
    keyboard_speed: float | None = None
    keyboard_action_space: str | None = None
    embodiment: str = DEFAULT_EMBODIMENT

    def validate_flow_control(self) -> None:
        self.steering.validate()
        get_embodiment(self.embodiment).action_layout(self.keyboard_action_space)


def validate_relative_positions(relative_positions, tcp_features: bool) -> None:
    """``relative_positions``: ``[start, length]`` slices of ``observation.environment_state``,
    each an object's or fixture's position (length 3: xyz, 2: xy), that the preprocessor turns into
    position minus the TCP's (which ``tcp_features`` computes)."""
    if not relative_positions:
        return
    if not tcp_features:
        raise InvalidInputError(
            "relative_positions are positions minus the TCP's: set --policy.tcp_features=true with them"
        )
    for sl in relative_positions:
        if len(sl) != 2 or sl[0] < 0 or sl[1] not in (2, 3):
            raise InvalidInputError(
                f"each of relative_positions is [start, length] with start >= 0 and length 2 (xy) or 3 (xyz), got {sl}"
            )


def validate_nearest_first(nearest_first: int, relative_positions) -> None:
    """``nearest_first``: how many leading ``relative_positions`` slices are interchangeable objects
    to give again nearest the TCP first; they must exist and be alike (the same length)."""
    if nearest_first == 0:
        return
    if not relative_positions:
        raise InvalidInputError(
            "nearest_first reorders relative_positions: set --policy.relative_positions too (the task's "
            "env.layout.position_slices(), objects first), or leave nearest_first at 0"
        )
    if nearest_first < 2 or nearest_first > len(relative_positions):
        raise InvalidInputError(
            f"nearest_first={nearest_first} reorders the first nearest_first of relative_positions "
            f"({len(relative_positions)} given): use 0 (off) or 2 to {len(relative_positions)}"
        )
    lengths = {n for _, n in relative_positions[:nearest_first]}
    if len(lengths) != 1:
        raise InvalidInputError(
            f"the first {nearest_first} relative_positions are sorted together, so they need one length; "
            f"got {relative_positions[:nearest_first]}: list the objects (xyz) before the fixtures (xy)"
        )


def nearest_dim(nearest_first: int, relative_positions) -> int:
    """Width of ``observation.nearest_pos``."""
    return relative_dim(relative_positions[:nearest_first])


def relative_dim(relative_positions) -> int:
    """Width of ``observation.relative_pos``."""
    return sum(n for _, n in relative_positions)


def validate_object_offsets(object_offsets) -> None:
    """``object_offsets``: ``[start, from, length]`` triples of ``observation.environment_state``:
    the position at ``start`` minus the one at ``from`` (length 3: xyz, 2: xy), two objects'."""
    for t in object_offsets or ():
        ints = isinstance(t, (list, tuple)) and all(isinstance(v, int) and not isinstance(v, bool) for v in t)
        if not ints or len(t) != 3 or min(t[0], t[1]) < 0 or t[2] not in (2, 3) or abs(t[0] - t[1]) < t[2]:
            raise InvalidInputError(
                "each of object_offsets is [start, from, length] (integers): the position at start minus "
                f"the one at from, two different objects' that do not overlap (length 2: xy, 3: xyz), got {t}"
            )


def object_offsets_dim(object_offsets) -> int:
    """Width of ``observation.object_offsets``."""
    return sum(t[2] for t in object_offsets or ())


def check_object_offsets_fit(object_offsets, input_features) -> None:
    """The triples lie inside the policy's ``observation.environment_state`` input."""
    if object_offsets:
        end = max(max(a, b) + n for a, b, n in object_offsets)
        _check_env_state_fits("object_offsets", object_offsets, end, input_features)


def check_relative_positions_fit(relative_positions, input_features) -> None:
    """The slices lie inside the policy's ``observation.environment_state`` input."""
    if not relative_positions:
        return
    end = max(a + n for a, n in relative_positions)
    _check_env_state_fits("relative_positions", relative_positions, end, input_features)


def _check_env_state_fits(option: str, value, end: int, input_features) -> None:
    env = (input_features or {}).get("observation.environment_state")
    if env is None:
        raise InvalidInputError(f"{option} need observation.environment_state among the policy's inputs")
    env_dim = env.shape[0]
    if end > env_dim:
        raise InvalidInputError(
            f"{option} {value} reach index {end - 1} of observation.environment_state, "
            f"which has {env_dim} dims: give the slices of this dataset's object positions"
        )


def policy_action_space_for(embodiment, config) -> str:
    """The action space a policy config acts in: its ``keyboard_action_space``, else the
    embodiment's one space of the policy's action width (a policy trained on ``ee_delta`` demos
    without the field still steers in ``ee_delta``); an ambiguous or unknown width is an error
    that names the flag."""
    space = getattr(config, "keyboard_action_space", None)
    if space is not None:
        return embodiment.action_layout(space).space
    action = (getattr(config, "output_features", None) or {}).get("action")
    shape = getattr(action, "shape", None) or (action.get("shape") if isinstance(action, dict) else None)
    default = embodiment.action_layout()
    if not shape or shape[0] == default.dim:
        return default.space
    fits = [s for s in embodiment.action_spaces if embodiment.action_layout(s).dim == shape[0]]
    if len(fits) == 1:
        return fits[0]
    raise EmbodimentMismatchError(
        f"the policy's actions have {shape[0]} dims, which fit {fits or 'none'} of the {embodiment.name} "
        f"embodiment's action spaces {list(embodiment.action_spaces)}: set --policy.keyboard_action_space"
    )


@contextlib.contextmanager
def tokenizer_override(processor_module, tokenizer_name: str):
    """Make a parent processor factory build its TokenizerProcessorStep with ``tokenizer_name``.

    The pi0/pi0.5 factories hard-code the hub tokenizer; swapping the step class the factory looks
    up keeps their pipeline (order, steps, saved JSON) exactly as LeRobot builds it. A packaged
    name (``flowcontrol:words``) builds the package's tokenizer step, which saves that name.
    """
    original = processor_module.TokenizerProcessorStep
    step = packaged_tokenizer_step() if tokenizer_name.startswith(PACKAGED_TOKENIZER_PREFIX) else original

    def make(*args, **kwargs):
        if kwargs.get("tokenizer_name") == PALIGEMMA_TOKENIZER:
            kwargs["tokenizer_name"] = tokenizer_name
            return step(*args, **kwargs)
        return original(*args, **kwargs)

    processor_module.TokenizerProcessorStep = make
    try:
        yield
    finally:
        processor_module.TokenizerProcessorStep = original
