"""``--env.type=flowcontrol_panda`` / ``flowcontrol_so101``: the simulations as LeRobot ``EnvConfig``s
for ``lerobot-eval``, each a thin configuration of the one tabletop world (its arm's name, its
cameras and action spaces)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

from lerobot_flowcontrol.core.errors import InvalidInputError
from lerobot_flowcontrol.teleop.control_rate import require_control_rate

from . import GYM_NAMESPACE, SO101_GYM_NAMESPACE, register_gym_envs
from .robots import make_task, sim_robot, task_for_target
from .tabletop import VIDEO_CAMERA, image_hw
from .tasks import ALLOWED_GAPS_CM


def env_state_dim(task: str, gap_cm: int = 4, robot: str = "panda") -> int:
    return make_task(task, gap_cm, robot=robot).layout().environment_state_dim


def _check_episode_length(steps: int | None, task, fps: int) -> None:
    # gym.make takes max_episode_steps itself (a TimeLimit): it can shorten an episode, not lengthen it.
    limit = int(task.max_seconds * fps)
    if steps is not None and not 0 < steps <= limit:
        raise InvalidInputError(
            f"--env.episode_length must be 1..{limit} control steps (the task's {task.max_seconds:g} s limit); got {steps}"
        )


def _features(
    embodiment,
    task: str,
    gap_cm: int,
    robot: str,
    cameras,
    obs_images: bool,
    hw,
    action_mode=None,
    video_size: int = 0,
):
    features = {
        "action": PolicyFeature(type=FeatureType.ACTION, shape=(embodiment.action_layout(action_mode).dim,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(embodiment.state_dim,)),
        "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(env_state_dim(task, gap_cm, robot),)),
    }
    features_map = {
        "action": "action",
        "agent_pos": "observation.state",
        "environment_state": "observation.environment_state",
    }
    shapes = dict.fromkeys(cameras, (*hw, 3)) if obs_images else {VIDEO_CAMERA: (video_size, video_size, 3)}
    for cam, shape in shapes.items():
        key = f"observation.images.{cam}"
        features[key] = PolicyFeature(type=FeatureType.VISUAL, shape=shape)
        features_map[key] = key
    return features, features_map


def _sim_settings(config: EnvConfig, settings: dict, embodiment, action_mode: str, instruction: str) -> dict:
    """LeRobot's gym settings (``EnvConfig.sim_settings``) with what LeRobot 0.7 cannot read off the
    env: the task's instruction (the prompt ``lerobot-eval`` gives language policies; without it
    the env reports its task name, as gymnasium's wrappers do not pass ``task_description`` on),
    what an action commands, and the embodiment's state and action names."""
    mode = "position" if action_mode == "joint_position" else "delta"
    settings["kwargs"]["instruction"] = instruction
    settings.update(
        control_mode=mode,
        semantics=f"{config.type}-{mode}-v1",
        state_names=tuple(embodiment.state_names),
        action_names=tuple(embodiment.action_names(action_mode)),
    )
    return settings


def _check_video_size(video_size: int) -> None:
    if video_size < 1:
        raise InvalidInputError(
            f"--env.video_size must be >= 1 (lerobot-eval writes its episode videos from that frame); got {video_size}"
        )


@dataclass
class TabletopEnvConfig(EnvConfig):
    """What the arms' env configs share; a subclass names its arm (``sim.robots``), its gym
    namespace and its defaults, and asks the arm for the rest."""

    robot: ClassVar[str]
    gym_namespace: ClassVar[str]
    gap_cm: ClassVar[int] = 4  # five_block's gap; an env config with five_block declares it a field

    task: str | None = "two_block"
    fps: int = 0  # the arm's control rate (set by the subclass)
    image_size: int = 224
    cameras: list[str] = field(default_factory=list)
    obs_images: bool = True
    video_size: int = 96
    action_mode: str = ""
    target: str = "any"
    episode_length: int | None = None
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    @property
    def arm(self):
        return sim_robot(self.robot)

    @property
    def embodiment(self):
        return self.arm.embodiment

    def __post_init__(self):
        arm = self.arm
        require_control_rate(
            arm.embodiment, self.fps, "--env.fps", "--env.fps", what=f"the simulated {arm.label}"
        )
        if self.task not in arm.task_names:
            raise InvalidInputError(
                f"--env.task must be one of {', '.join(arm.task_names)}; got {self.task!r}"
            )
        if self.gap_cm not in ALLOWED_GAPS_CM:
            raise InvalidInputError(f"--env.gap_cm must be one of {ALLOWED_GAPS_CM}; got {self.gap_cm}")
        if self.action_mode not in self.embodiment.action_spaces:
            raise InvalidInputError(
                f"--env.action_mode must be one of {self.embodiment.action_spaces}; got {self.action_mode!r}"
            )
        _check_episode_length(
            self.episode_length, task_for_target(self.task, self.gap_cm, self.robot, self.target), self.fps
        )
        hw = image_hw(self.image_size)
        bad = [c for c in self.cameras if c not in arm.cameras]
        if bad:
            raise InvalidInputError(f"--env.cameras: unknown {bad}; available {list(arm.cameras)}")
        _check_video_size(self.video_size)
        self.features, self.features_map = _features(
            self.embodiment,
            self.task,
            self.gap_cm,
            self.robot,
            self.cameras,
            self.obs_images,
            hw,
            self.action_mode,
            self.video_size,
        )

    @property
    def gym_id(self) -> str:
        """The id LeRobot passes to ``gym.make``, registered on first use in whichever process asks.

        ``lerobot-eval`` builds batched envs in forkserver workers, which unpickle this config and
        ask for the id there; nothing else registers the plugin in those processes.
        """
        register_gym_envs()
        return f"{self.gym_namespace}/{self.task}"

    @property
    def gym_kwargs(self) -> dict:
        return {
            "image_size": self.image_size,
            "cameras": tuple(self.cameras),
            "obs_images": self.obs_images,
            "video_size": self.video_size,
            "action_mode": self.action_mode,
            "gap_cm": self.gap_cm,
            "target": self.target,
            "max_episode_steps": self.episode_length,
            "publish_to_bus": True,
        }

    def sim_settings(self) -> dict:
        instruction = task_for_target(self.task, self.gap_cm, self.robot, self.target).instruction
        return _sim_settings(self, super().sim_settings(), self.embodiment, self.action_mode, instruction)


@EnvConfig.register_subclass("flowcontrol_panda")
@dataclass
class FlowControlPandaEnvConfig(TabletopEnvConfig):
    """The simulated DROID-like Panda. ``task``: two_block | five_block | marker_bowl | cup_stack.

    ``image_size`` is the camera height = width (0 is rejected). ``obs_images=false`` gives a
    state-only observation with one small picture, the scene camera at ``video_size`` as
    ``observation.images.video``: ``lerobot-eval`` writes its episode videos from the observation's
    first image and stops on an env without one. ``gap_cm`` (five_block): 0, 2 or 4. ``target`` (two_block):
    ``any``, ``left`` or ``right``, the block whose placing counts as success (``pc_success`` then
    measures intent-following). ``episode_length``: control steps, default the task's time limit.
    ``fps`` is the Panda embodiment's control rate (another value is refused). ``action_mode``: the
    policy's action space, ``joint_velocity`` (DROID's, the default), ``joint_position`` or
    ``ee_delta`` (LIBERO's 7-D end-effector deltas, applied through the env's own IK).

    Each env publishes its observations on the observation bus, so ``--policy.key_source=operator:...``
    (a simulated person) can watch the scene: that needs the env in ``lerobot-eval``'s own process,
    which ``--eval.batch_size=1`` gives (a steered run refuses larger batches: one key source
    steers one robot).
    """

    robot: ClassVar[str] = "panda"
    gym_namespace: ClassVar[str] = GYM_NAMESPACE

    fps: int = sim_robot("panda").embodiment.control_hz
    cameras: list[str] = field(default_factory=lambda: list(sim_robot("panda").cameras))
    action_mode: str = "joint_velocity"
    gap_cm: int = 4


@EnvConfig.register_subclass("flowcontrol_so101")
@dataclass
class FlowControlSO101EnvConfig(TabletopEnvConfig):
    """The simulated SO-101 arm, in ``so101_follower``'s units (degrees, gripper 0-100).

    ``task``: two_block. ``cameras``: front, wrist; ``image_size`` their height = width
    (``obs_images=false``: state only, plus the front camera at ``video_size`` as
    ``observation.images.video`` for ``lerobot-eval``'s videos, as for the Panda). ``target``: ``any``, ``left`` or
    ``right`` (as for the Panda). ``episode_length``: control steps, default the task's time limit.
    ``fps`` is the SO-101 embodiment's control rate (another value is refused). ``action_mode``:
    ``joint_position`` (``so101_follower``'s). Observations are published for simulated operators
    as for the Panda.
    """

    robot: ClassVar[str] = "so101"
    gym_namespace: ClassVar[str] = SO101_GYM_NAMESPACE

    fps: int = sim_robot("so101").embodiment.control_hz
    cameras: list[str] = field(default_factory=lambda: list(sim_robot("so101").cameras))
    action_mode: str = "joint_position"
