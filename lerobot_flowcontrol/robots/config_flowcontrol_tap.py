from __future__ import annotations

import ast
import contextlib
import json
from dataclasses import dataclass, field

from lerobot.robots.config import RobotConfig

from lerobot_flowcontrol.core.config import EscalationConfig
from lerobot_flowcontrol.core.errors import InvalidInputError


@RobotConfig.register_subclass("flowcontrol_tap")
@dataclass(kw_only=True)
class FlowControlTapConfig(RobotConfig):
    """``--robot.type=flowcontrol_tap --robot.inner='{"type": "<robot type>", "port": "/dev/ttyACM0"}'``.

    Forwards everything to the inner robot (given as the JSON of its config, since a robot config
    cannot nest another robot choice in draccus) and publishes each observation on the
    observation bus, so the ``flowcontrol_keyboard`` teleop can run its policy on it.

    Attributes:
        inner: the inner robot's config as JSON, with its ``type``.
        embodiment: the embodiment the inner robot must fit (``lerobot_flowcontrol.embodiment``);
            None: whichever its features fit. A robot that fits none is refused at connect.
        key_source: the person's keys at the robot, for a policy served remotely
            (``lerobot-rollout --inference.type=remote``, which takes no ``--policy``): the kinds of
            ``--policy.key_source`` (``scripted:`` for none). The tap then adds the steering
            components of :mod:`lerobot_flowcontrol.teleop.remote_steering` to the observation and
            ``steer.epoch`` to the action, and executes only actions sampled for the keys held now.
            None: no steering features (the tap is transparent).
        keymap / keyboard_speed / keyboard_action_space: as the ``flowcontrol_keyboard`` teleop
            (the action space defaults to the one the inner robot's actions are).
        steer_horizon: the served policy's ``steering.tau`` (the user action's steps).
        environment_state: also send the simulated inner robot's object poses (for a policy with
            ``observation.environment_state``, as the shipped simulation policies).
        escalation: how the keys' escalation level rises and falls here, at the robot (the
            served policy turns the level it receives into K with its own ``steering.escalation``);
            ``--robot.escalation.enabled=false`` sends level 0.
    """

    inner: str = ""
    embodiment: str | None = None
    key_source: str | None = None
    keymap: str = "arrows"
    keyboard_speed: float | None = None
    keyboard_action_space: str | None = None
    steer_horizon: int = 8
    environment_state: bool = False
    escalation: EscalationConfig = field(default_factory=EscalationConfig)

    def __post_init__(self):
        super().__post_init__()
        if self.steer_horizon < 1:
            raise InvalidInputError(f"--robot.steer_horizon must be >= 1; got {self.steer_horizon}")
        if self.environment_state and self.key_source is None:
            raise InvalidInputError(
                "--robot.environment_state is sent with the steering to a remote policy: pass --robot.key_source too"
            )

    @property
    def inner_type(self) -> str:
        """The inner robot's type as given (LeRobot's config classes may serve several type names)."""
        return self.inner_spec()["type"]

    def inner_spec(self) -> dict:
        """``inner`` as a dict. On the command line draccus reads the JSON as YAML and hands over the
        resulting dict's Python repr, so both forms are accepted."""
        spec = None
        try:
            spec = json.loads(self.inner)
        except json.JSONDecodeError:
            with contextlib.suppress(ValueError, SyntaxError):
                spec = ast.literal_eval(self.inner)
        if spec is None:
            raise InvalidInputError(
                f"--robot.inner must be the JSON of a robot config with a 'type'; got {self.inner!r}"
            )
        if not isinstance(spec, dict) or "type" not in spec:
            raise InvalidInputError(
                '--robot.inner needs a "type", e.g. \'{"type": "flowcontrol_panda_sim"}\''
            )
        return spec

    def inner_config(self) -> RobotConfig:
        import draccus

        return draccus.decode(RobotConfig, self.inner_spec())
