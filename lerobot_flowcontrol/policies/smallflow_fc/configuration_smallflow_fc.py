"""``smallflow_fc``: a small pi0-style flow-matching policy that runs on a laptop CPU.

Same action expert conventions as pi0.5-DROID (chunk 16, 8 executed, 10 Euler steps, LeRobot's
t = 1 -> 0 flow, quantile-normalised 8-D joint-velocity actions), conditioned on the robot state
(and, with ``tcp_features``, the TCP position from forward kinematics) and the object poses
(``observation.environment_state``) at a few past frames
(``obs_history``), which is what keeps a chosen mode committed between chunks: the arm's recent
motion tells the policy which block it was heading for. Cameras are left out to fit a 2-core
training budget. Steered by the same ``FlowSteeringMixin`` as ``pi05_fc``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim.optimizers import AdamWConfig
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig
from lerobot.policies.rtc.configuration_rtc import RTCConfig

from lerobot_flowcontrol.core.errors import InvalidInputError

from ..common import (
    FlowControlFields,
    check_object_offsets_fit,
    check_relative_positions_fit,
    validate_nearest_first,
    validate_object_offsets,
    validate_relative_positions,
)

OBS_TCP = "observation.tcp_pos"  # the preprocessor adds it when ``tcp_features`` (3-D)
# ... and this, with ``relative_positions``: each listed position minus the TCP's
OBS_RELATIVE = "observation.relative_pos"
# ... and this, with ``nearest_first``: the same relative positions reordered, nearest the TCP first
OBS_NEAREST = "observation.nearest_pos"
# ... and this, with ``object_offsets``: one object's position minus another's
OBS_OFFSETS = "observation.object_offsets"


@PreTrainedConfig.register_subclass("smallflow_fc")
@dataclass
class SmallFlowFCConfig(PreTrainedConfig, FlowControlFields):
    n_obs_steps: int = 1
    obs_history: list[int] = field(default_factory=lambda: [-6, -3, 0])
    # Optionally also condition on the last executed actions. Off by default: with past actions the
    # policy copied them and lagged at every reversal, the classic copycat failure of behaviour
    # cloning with action history (docs/smallflow-model-card.md).
    action_history: int = 0
    # Share of training samples whose action history is hidden (all padding): the policy must act
    # from the state alone, and uses the history as a hint of the chosen mode rather than copying it.
    action_history_dropout: float = 0.0
    # Also condition on the TCP position, computed from the joints by forward kinematics in the
    # preprocessor (``observation.tcp_pos``): grasps and places then see their Cartesian error
    # directly instead of through a learned FK (see processor_smallflow_fc).
    tcp_features: bool = False
    # Also condition on objects' positions relative to the TCP: ``[start, length]`` slices of
    # ``observation.environment_state`` (length 3: xyz, 2: a fixture's xy), each minus the TCP's
    # position, in the TCP feature's scale. Why: grasping and placing are then a map from one small
    # vector to a motion, not a difference the network must form between two absolute inputs.
    # The slices are the task's state layout: ``env.layout.position_slices()`` (sim.scene.SceneLayout).
    relative_positions: list[list[int]] = field(default_factory=list)
    # Also condition on the first ``nearest_first`` of ``relative_positions`` (interchangeable
    # objects, such as five_block's blocks) again, sorted by their xy distance to the TCP, nearest
    # first (``observation.nearest_pos``). Why: with objects a few centimetres apart a policy that
    # must pick the nearest one out of a fixed order grasps between two of them
    # (docs/smallflow-model-card.md); in nearest-first order the object under the gripper is always
    # the first input, so the final approach servos to whichever object the arm (or a steer) brought
    # it over. The order flips where the TCP crosses the midline between two objects, so far from
    # them the fixed-order inputs carry the choice. 0: off.
    nearest_first: int = 0
    # Also condition on one object's position relative to another's: ``[start, from, length]``
    # triples of ``observation.environment_state`` (the position at ``start`` minus the one at
    # ``from``), at a finer scale than the TCP's and clipped (processor_smallflow_fc.OFFSET_SCALE).
    # Why: a place that must line a held object up with another (cup_stack's held cup over the
    # base, within the 1.5 cm nesting needs) is then a map from that one small vector, not a
    # difference of two TCP-relative inputs, each a grasp offset away from the object. Needs no
    # tcp_features. Empty: off.
    object_offsets: list[list[int]] = field(default_factory=list)
    # Clip the normalised observation inputs to +-obs_clip (in the training data's standard
    # deviations; the TCP features, scaled to about unit, stay well inside), in training and at
    # inference. Why: a component that is near-constant in the demos has a tiny std, so a small
    # unseen deviation becomes a huge input. On two_block a held block that tilts in the fingers
    # puts its quaternion's x tens of std out, and the unclipped policy opened the gripper
    # mid-transport (docs/smallflow-model-card.md). None: no clipping (the default, so older
    # checkpoints act as they were trained).
    obs_clip: float | None = None
    # Real-Time Chunking, as pi0.5 has it (``lerobot-rollout --inference.type=rtc`` sets it).
    rtc_config: RTCConfig | None = None
    chunk_size: int = 16
    n_action_steps: int = 8
    max_action_dim: int = 8  # no padding: the noise has the action's width
    num_inference_steps: int = 10
    width: int = 128
    depth: int = 4
    heads: int = 4
    mlp_ratio: int = 4
    dropout: float = 0.0
    time_sampling_beta_alpha: float = 1.5
    time_sampling_beta_beta: float = 1.0
    time_sampling_scale: float = 0.999
    time_sampling_offset: float = 0.001
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.QUANTILES,
        }
    )
    optimizer_lr: float = 3e-4
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 1.0
    scheduler_warmup_steps: int = 300
    scheduler_decay_steps: int = 12_000
    scheduler_decay_lr: float = 3e-5

    def __post_init__(self):
        super().__post_init__()
        self.validate_flow_control()
        if not self.obs_history or max(self.obs_history) != 0:
            raise InvalidInputError(f"obs_history must end at the current frame 0, got {self.obs_history}")
        if self.obs_clip is not None and self.obs_clip <= 0:
            raise InvalidInputError(
                f"obs_clip must be > 0 (standard deviations) or None for no clipping, got {self.obs_clip}"
            )
        validate_relative_positions(self.relative_positions, self.tcp_features)
        validate_nearest_first(self.nearest_first, self.relative_positions)
        validate_object_offsets(self.object_offsets)
        if self.action_history < 0:
            raise InvalidInputError(f"action_history must be >= 0, got {self.action_history}")
        if self.n_action_steps > self.chunk_size:
            raise InvalidInputError("n_action_steps cannot exceed chunk_size")

    def validate_features(self) -> None:
        if "observation.state" not in self.input_features:
            raise InvalidInputError("smallflow_fc needs observation.state")
        if self.action_feature is None:
            raise InvalidInputError("smallflow_fc needs an action feature")
        check_relative_positions_fit(self.relative_positions, self.input_features)
        check_object_offsets_fit(self.object_offsets, self.input_features)
        a = self.action_feature.shape[0]
        if a > self.max_action_dim:
            self.max_action_dim = a

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self):
        return CosineDecayWithWarmupSchedulerConfig(
            peak_lr=self.optimizer_lr,
            decay_lr=self.scheduler_decay_lr,
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps,
        )

    @property
    def observation_delta_indices(self) -> list:
        return list(self.obs_history)

    @property
    def action_delta_indices(self) -> list:
        return list(range(-self.action_history, self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None
