"""``pi05_fc``: LeRobot's pi0.5 with flow-control steering. Loads every ``pi05`` checkpoint."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import PreTrainedConfig
from lerobot.policies.pi05.configuration_pi05 import PI05Config

from ..backbone import BackboneConfig
from ..common import FlowControlFields, validate_relative_positions


@PreTrainedConfig.register_subclass("pi05_fc")
@dataclass
class PI05FCConfig(PI05Config, FlowControlFields):
    """Attributes (besides :class:`~lerobot_flowcontrol.policies.common.FlowControlFields`):
    backbone: the Gemma / SigLIP sizes and vocabulary of a model smaller than PaliGemma
        (``--policy.backbone.*``; :mod:`lerobot_flowcontrol.policies.backbone`); None: the
        ``paligemma_variant`` / ``action_expert_variant`` LeRobot builds.
    prompt_state_features: observation features whose normalised values follow
        ``observation.state`` in pi0.5's state prompt (one token per dim), e.g.
        ``["observation.environment_state"]``, the simulation's object poses, for a model trained
        from scratch that cannot yet find objects in its cameras. Empty: pi0.5's own prompt.
    tcp_features: also put the TCP's position in the state prompt: forward kinematics of the
        embodiment (Pinocchio) of the raw joints, centred on its workspace, 25 cm per unit (2 mm
        per prompt bin). A policy acting in joint space must place objects given in Cartesian
        coordinates; learning forward kinematics from discretised joint tokens is imprecise.
    relative_positions: ``[start, length]`` slices of ``observation.environment_state`` (an
        object's xyz or a fixture's xy; ``SceneLayout.position_slices()`` gives a task's), each put
        in the prompt minus the TCP's position at the TCP's scale, after the TCP. Needs
        ``tcp_features``. Placing to a centimetre is then reading one small number per axis, not
        subtracting two prompt tokens.
    """

    backbone: BackboneConfig | None = None
    prompt_state_features: list[str] = field(default_factory=list)
    tcp_features: bool = False
    relative_positions: list[list[int]] = field(default_factory=list)

    def __post_init__(self):
        super().__post_init__()
        self.validate_flow_control()
        validate_relative_positions(self.relative_positions, self.tcp_features)
        if self.backbone is not None:
            self.backbone.validate()
