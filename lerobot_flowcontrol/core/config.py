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
class EscalationConfig:
    """Steering that grows while the robot does not go where the person asks (a late press), and
    falls back to the initial condition alone once it does.

    The key side measures the disagreement every control tick, for free: the TCP's motion along
    the held key's direction over the last ``window_s``, as a share of the key's speed. While a
    direction key is held and that share is below ``follow_ratio``, a pressure rises from 0 to 1
    in ``rise_s`` with the arm at rest, up to three times faster with the arm moving away from
    the key; while the motion follows, it falls back in ``fall_s``. A press that starts after at
    least ``calm_s`` with no direction key held (the episode's first, or a person who watched the
    arm and now disagrees with it) rises in ``calm_rise_s`` instead: a tap soon after another is
    a correction near the goal, which the policy is right to resist. After a release it is
    kept for ``memory_s`` (a person taps a key for 0.3-0.7 s and looks), then falls; a key
    opposite to the last one (the person correcting an overshoot) drops it to 0 at once. The
    level is the pressure in ``levels`` steps, so a rise re-plans at most ``levels`` times. At
    level ``l`` in [0, 1] the chunk is sampled with ``K = max(perturb_steps, round(l *
    max_perturb_steps))`` pushed Euler steps (velocity and delta action spaces only: the push adds
    the user action per step, which an absolute joint position would overshoot), and the key's
    speed is ``1 + l * (max_speed_scale - 1)`` times its own. Level 0 is plain flow control.

    Attributes:
        enabled: escalate (True) or keep the level at 0.
        max_perturb_steps: K at the top level (at most the flow's Euler steps).
        max_speed_scale: the key speed's multiplier at the top level.
        rise_s / fall_s: seconds for the pressure to go 0 -> 1 / 1 -> 0.
        calm_rise_s: ``rise_s`` of a press that starts after a calm spell.
        calm_s: seconds with no direction key held that make the next press a calm one.
        memory_s: seconds the pressure is kept after a release.
        window_s: seconds of TCP motion the disagreement is measured over.
        follow_ratio: the share of the key speed along its direction that counts as following.
        levels: steps of the level (each one a re-plan).
    """

    enabled: bool = True
    max_perturb_steps: int = 10
    max_speed_scale: float = 3.0
    rise_s: float = 1.0
    fall_s: float = 0.6
    calm_rise_s: float = 0.2
    calm_s: float = 3.0
    memory_s: float = 1.0
    window_s: float = 0.2
    follow_ratio: float = 0.5
    levels: int = 3

    def __post_init__(self) -> None:
        if self.max_perturb_steps < 0:
            raise InvalidInputError(
                f"escalation max_perturb_steps must be >= 0, got {self.max_perturb_steps}"
            )
        if self.max_speed_scale < 1.0:
            raise InvalidInputError(f"escalation max_speed_scale must be >= 1, got {self.max_speed_scale}")
        for name in ("rise_s", "fall_s", "calm_rise_s", "calm_s", "window_s"):
            if getattr(self, name) <= 0:
                raise InvalidInputError(f"escalation {name} must be > 0 seconds, got {getattr(self, name)}")
        if self.memory_s < 0:
            raise InvalidInputError(f"escalation memory_s must be >= 0 seconds, got {self.memory_s}")
        if not 0.0 < self.follow_ratio <= 1.0:
            raise InvalidInputError(f"escalation follow_ratio must be in (0, 1], got {self.follow_ratio}")
        if self.levels < 1:
            raise InvalidInputError(f"escalation levels must be >= 1, got {self.levels}")

    def perturb_steps_at(self, level: float, base: int) -> int:
        """K for a chunk sampled at ``level`` (never below the configured ``base``)."""
        if not self.enabled or level <= 0:
            return base
        return max(base, round(level * self.max_perturb_steps))

    def speed_scale_at(self, level: float) -> float:
        return 1.0 + (level * (self.max_speed_scale - 1.0) if self.enabled else 0.0)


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
        escalation: stronger steering while the robot does not follow the keys (:class:`EscalationConfig`).
    """

    mode: str = "set"
    tau: int = 8
    dims: list[int] = field(default_factory=list)
    scale: float = 1.0
    perturb_steps: int = 0
    perturb_scale: float = 1.0
    on_invalid: str = "raise"
    gamma: float = 0.5
    escalation: EscalationConfig = field(default_factory=EscalationConfig)

    def __post_init__(self) -> None:
        if isinstance(self.escalation, dict):  # from a saved config.json
            self.escalation = EscalationConfig(**self.escalation)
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
