"""The steering method itself, in pure torch: no LeRobot, transformers, MuJoCo or Pinocchio.

Time convention. LeRobot (like openpi) integrates the flow ODE from t = 1 (noise) to t = 0 (action)
with ``dt = -1 / num_steps`` and ``x <- x + dt * v``. The paper writes the same ODE the other way
round (x_0 noise, x_1 action). Mapping: the paper's ``x_0`` (the initial condition) is LeRobot's
``x_{t=1}``; the paper's "first K flow steps" ``x_{kΔt}, k = 1..K`` are the first K Euler steps
LeRobot takes, i.e. those starting at t = 1, 1 - 1/N, ..., 1 - (K-1)/N.

- :mod:`.config`: :class:`SteeringConfig` (mode, tau, dims, scale, K).
- :mod:`.initial_condition`: the steered entries and the initial condition.
- :mod:`.velocity`: the per-step push and the diagnostics.
- :mod:`.strategy`: the policy-side seam (:class:`FlowSampler`) and flow control as a strategy.
- :mod:`.normalization`: the policy's action statistics, robot units <-> normalised.
- :mod:`.errors`: :class:`FlowControlError`, the root of every error the package raises.
"""

from .config import BASELINE_MODES, FLOW_CONTROL_MODES, STEER_MODES, EscalationConfig, SteeringConfig
from .errors import (
    EmbodimentMismatchError,
    FlowControlError,
    SteeringInputError,
    SteeringUnavailableError,
    WeightsNotLoadedError,
)
from .initial_condition import (
    check_user_action,
    expand_user_action,
    initial_condition,
    resolve_dims,
    steer_mask,
)
from .normalization import ActionNormalizer
from .strategy import FlowControl, FlowSampler, SteeredChunk, SteeringStrategy, VelocityHook
from .velocity import SteeredVelocity, SteeringDiagnostics

__all__ = [
    "BASELINE_MODES",
    "FLOW_CONTROL_MODES",
    "STEER_MODES",
    "ActionNormalizer",
    "EscalationConfig",
    "EmbodimentMismatchError",
    "FlowControl",
    "FlowControlError",
    "FlowSampler",
    "SteeredChunk",
    "SteeredVelocity",
    "SteeringConfig",
    "SteeringDiagnostics",
    "SteeringInputError",
    "SteeringStrategy",
    "SteeringUnavailableError",
    "VelocityHook",
    "WeightsNotLoadedError",
    "check_user_action",
    "expand_user_action",
    "initial_condition",
    "resolve_dims",
    "steer_mask",
]
