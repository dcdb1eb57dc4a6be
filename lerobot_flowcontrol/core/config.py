"""How a user action becomes the flow's initial condition: :class:`SteeringConfig`."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot_flowcontrol.core.errors import InvalidInputError

#: Flow control itself: write the user action into the initial noise, or add it.
FLOW_CONTROL_MODES = ("set", "add")
#: Rival methods (``lerobot_flowcontrol.baselines``), for comparison.
BASELINE_MODES = ("partial", "inversion", "override")
STEER_MODES = FLOW_CONTROL_MODES + BASELINE_MODES


@dataclass
class SteeringConfig:
    """How a user action becomes the flow's initial condition.

    Attributes:
        mode: ``"set"`` replaces the noise on the steered entries with ``scale * u``;
            ``"add"`` adds ``scale * u`` to the noise; ``partial`` / ``inversion`` / ``override``
            are the rival methods of :mod:`lerobot_flowcontrol.baselines`.
        tau: number of leading chunk steps that are steered (0 disables steering).
        dims: action dims to steer; empty means the embodiment's arm dims.
        scale: multiplier on the (normalised) user action before it enters the noise.
        perturb_steps: ``K``, the number of leading Euler steps that are also pushed toward the
            user action (the paper's "change of mind", Appendix C). 0 = initial condition only.
        perturb_scale: multiplier on the per-step push ``u * sqrt(|dt|)``.
        on_invalid: what to do with a NaN/inf user action: ``"raise"`` or ``"ignore"`` (warn and
            run unsteered).
        gamma: noise level for ``mode="partial"`` (a point of the Euler grid, e.g. 0.5 for 10 steps).
    """

    mode: str = "set"
    tau: int = 8
    dims: list[int] = field(default_factory=list)
    scale: float = 1.0
    perturb_steps: int = 0
    perturb_scale: float = 1.0
    on_invalid: str = "raise"
    gamma: float = 0.5

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        if self.mode not in STEER_MODES:
            raise InvalidInputError(f"steering mode must be one of {STEER_MODES}, got {self.mode!r}")
        if self.tau < 0:
            raise InvalidInputError(f"steering tau must be >= 0 (number of chunk steps), got {self.tau}")
        if self.perturb_steps < 0:
            raise InvalidInputError(f"steering perturb_steps (K) must be >= 0, got {self.perturb_steps}")
        if self.on_invalid not in ("raise", "ignore"):
            raise InvalidInputError(
                f"steering on_invalid must be 'raise' or 'ignore', got {self.on_invalid!r}"
            )
        if not 0.0 <= self.gamma <= 1.0:
            raise InvalidInputError(
                f"steering gamma (partial noising level) must be in [0, 1], got {self.gamma}"
            )
        if any(d < 0 for d in self.dims):
            raise InvalidInputError(f"steering dims must be non-negative action indices, got {self.dims}")
