from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig


@TeleoperatorConfig.register_subclass("flowcontrol_keyboard")
@dataclass(kw_only=True)
class FlowControlKeyboardConfig(TeleoperatorConfig):
    """``--teleop.type=flowcontrol_keyboard``: a ``*_fc`` policy acts; held keys steer it.

    Attributes:
        policy_path: a ``*_fc`` checkpoint directory (``lerobot-flowcontrol convert`` makes one).
        key_source: ``auto`` | ``desktop`` | ``terminal`` | ``scripted:KEY@START-END,...`` |
            ``operator:<expert|average|novice>[,target=...][,seed=N]`` (a simulated person who knows the
            goal and steers when the policy heads the wrong way; needs ``flowcontrol_panda_sim``).
        keymap: ``arrows`` (default; LeRobot's keyboard end-effector layout) or ``ijkl``. In a
            desktop session ``lerobot-record``'s own listener also takes the left / right arrows
            (re-record / next episode): use ``ijkl`` there.
        speed: end-effector speed of a held direction key, m/s; default the policy's embodiment's
            (the Panda's 0.10, the SO-101's 0.05).
        action_space: ``joint_velocity`` (pi0.5-DROID), ``joint_position`` or ``ee_delta`` (LIBERO's
            end-effector deltas) policies; default the policy's own (its saved
            ``keyboard_action_space``), else its embodiment's first (the Panda's ``joint_velocity``,
            the SO-101's ``joint_position``). A value that differs from the policy's saved one is refused.
        task: the language instruction; default: the simulated robot's task, else empty.
        device: torch device for the policy.
        dataset_root: where ``lerobot-record`` writes; default read from its ``--dataset.root``
            (or ``--dataset.repo_id``). The steering log and labels are attached there on exit.
        seed: torch seed, so the same seed gives the same actions: episode N of a recording samples
            with seed + N, whatever ran before it.
    """

    policy_path: str
    key_source: str = "auto"
    keymap: str = "arrows"
    speed: float | None = None
    action_space: str | None = None
    task: str | None = None
    device: str = "cpu"
    dataset_root: str | None = None
    seed: int = 0
