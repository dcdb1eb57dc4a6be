"""Closed-loop rollouts of a steerable policy in the sim, with scripted operators.

Every condition runs the same env seeds and the same torch seeds, so conditions are paired.
Reported per episode: ``reached`` (which object the gripper first went down to), ``picked``
(objects lifted > 3 cm), ``placed``, ``success`` and time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from lerobot_flowcontrol.core.errors import InvalidInputError
from lerobot_flowcontrol.sim.experts import ScriptedExpert
from lerobot_flowcontrol.sim.robots import sim_robot_of
from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv
from lerobot_flowcontrol.teleop.keymaps import KeyState
from lerobot_flowcontrol.teleop.user_action import KeyboardSteering, KeyboardSteeringConfig

Operator = Callable[[FlowControlPandaEnv, int], KeyState]


def press_left_until_near_left_block(margin: float | None = None, start_s: float = 0.0) -> Operator:
    """The paper's user path on two_block: from ``start_s`` on, hold "left" until the TCP is within
    ``margin`` of the left block in y (default: the simulated robot's ``key_release_margin``, 5 cm
    on the Panda), then let go for the rest of the episode (a late start is the paper's "change of
    mind")."""
    state = {"released": False}

    def op(env, step: int) -> KeyState:
        if step == 0:
            state["released"] = False
        m = sim_robot_of(env).key_release_margin if margin is None else margin
        if state["released"] or step < round(start_s * env.control_hz):
            return KeyState()
        if env.tcp_pos[1] >= env.object_pose("block_left")[0][1] - m:
            state["released"] = True
            return KeyState()
        return KeyState(frozenset({"left"}))

    return op


def load_policy(path: str, device: str = "cpu"):
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    from lerobot_flowcontrol.policies.registry import register_processor_steps

    register_processor_steps()  # the steps a saved pipeline of the plugin's may name
    cfg = PreTrainedConfig.from_pretrained(path)
    cfg.device = device
    policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg).eval()
    pre, post = make_pre_post_processors(
        cfg, pretrained_path=path, preprocessor_overrides={"device_processor": {"device": device}}
    )
    return policy, pre, post


# A fixed steering input held at every chunk (the paper's joint-1 protocol): normalised value per dim.
@dataclass(frozen=True)
class JointInput:
    dims: tuple[int, ...] = (0,)
    value: float = 1.0  # normalised action units; +1 on joint 1 turns the base toward +y (left)


@dataclass
class EpisodeResult:
    seed: int
    success: bool
    reached: str
    picked: list
    placed: str
    seconds: float
    steered_steps: int
    alignment: list = field(default_factory=list)  # (step, mean IC alignment) of each steered chunk
    frames: list = field(default_factory=list)  # (step, scene image) when asked for
    sample_distance: list = field(
        default_factory=list
    )  # (steered?, distance to the policy's own samples) per chunk


class SampleDistanceProbe:
    """Conformity of each fresh chunk: its distance to the policy's own unsteered samples.

    Observes the policy's chunks for an episode (``policy.observe_chunks``). After every chunk it
    draws ``samples`` unsteered chunks for the same (history-stacked) observation
    (``policy.sample_unsteered``, which leaves the RNG stream and the steering state alone, so the
    episode is exactly the one it would have been without the probe) and records the RMS distance,
    in normalised action units over the executed steps, from the chunk to the nearest of them,
    as ``(steered, distance, K)`` (K: the chunk's pushed Euler steps, escalated or not; 0 unsteered).
    """

    def __init__(self, policy, samples: int = 8) -> None:
        self.policy, self.samples, self.records = policy, samples, []
        self._observing = None

    def __call__(self, batch: dict, out: torch.Tensor, steered: bool) -> None:
        rep = {
            k: (
                v.repeat_interleave(self.samples, 0)
                if torch.is_tensor(v)
                else v * self.samples
                if isinstance(v, list)
                else v
            )
            for k, v in batch.items()
        }
        ref = self.policy.sample_unsteered(rep)
        n = self.policy.config.n_action_steps
        d = (ref[:, :n] - out[:, :n].repeat_interleave(self.samples, 0)).pow(2).mean(dim=(1, 2)).sqrt()
        k = (self.policy.steering_state.last_perturb_steps or 0) if steered else 0
        self.records.append((steered, float(d.min()), k))

    def __enter__(self) -> SampleDistanceProbe:
        self._observing = self.policy.observe_chunks(self)
        self._observing.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._observing.__exit__(*exc)


def steer_with_keys(
    policy, steering: KeyboardSteering, env, keys: KeyState, tau: int | None = None, ticks: int = 1
):
    """One reading of the keyboard path in the sim, ``ticks`` control ticks after the last: the keys'
    user action at the env's joint state, set on the policy (or steering cleared when no key acts).
    Returns the input, or None."""
    inp = steering.user_action(env.q, env.gripper, keys, tau or max(1, policy.config.steering.tau), ticks)
    if inp is None:
        policy.clear_steering()
    else:
        policy.set_steering(
            torch.from_numpy(inp.action), dims=inp.dims, signature=inp.signature, level=inp.level
        )
    return inp


def observation_batch(obs, env) -> dict:
    """A sim observation as the policy batch the pre-processor takes: the state, the object poses,
    the task and, when the env renders them, each camera as ``observation.images.<cam>`` (float
    CHW in [0, 1], as LeRobot's datasets give frames)."""
    batch = {
        "observation.state": torch.from_numpy(obs["agent_pos"])[None],
        "observation.environment_state": torch.from_numpy(obs["environment_state"])[None],
        "task": [env.task_description],
    }
    for cam, img in obs.get("pixels", {}).items():
        batch[f"observation.images.{cam}"] = (
            torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).float().div_(255.0)[None]
        )
    return batch


def policy_env_kwargs(policy) -> dict:
    """The env keywords that give ``policy`` its inputs: its action space and, for a policy with
    cameras, those cameras rendered at its image size (a state-only policy gets no rendering)."""
    kwargs = {"action_mode": policy.action_layout.space}
    cams = [k.removeprefix("observation.images.") for k in policy.config.image_features]
    if not cams:
        return {**kwargs, "obs_images": False}
    sizes = {tuple(policy.config.input_features[f"observation.images.{c}"].shape[1:]) for c in cams}
    if len(sizes) != 1:
        raise InvalidInputError(f"the policy's cameras {cams} have different sizes {sorted(sizes)}")
    return {**kwargs, "obs_images": True, "cameras": tuple(cams), "image_size": sizes.pop()}


def run_episode(
    policy,
    pre,
    post,
    env,
    seed: int,
    operator: Operator | None = None,
    steering: KeyboardSteering | None = None,
    joint_input: JointInput | None = None,
    expert_side: str | None = None,
    handover_steps: int = 0,
    frame_every: int = 0,
    sample_distance: int = 0,
    on_step: Callable[[dict, np.ndarray], None] | None = None,
) -> EpisodeResult:
    """One closed-loop episode. ``operator`` presses keys (through IK, as a user would);
    ``joint_input`` holds a normalised input at every chunk; with ``expert_side`` the scripted
    expert drives the first ``handover_steps`` steps toward that block, then the policy takes over
    (its observation and action history filled from the expert's steps). ``sample_distance=S``
    measures every chunk's distance to S of the policy's own samples (:class:`SampleDistanceProbe`).
    ``on_step(obs, action)`` sees each policy step: the observation and the action executed from it."""
    if sample_distance:
        with SampleDistanceProbe(policy, sample_distance) as probe:
            res = run_episode(
                policy,
                pre,
                post,
                env,
                seed,
                operator,
                steering,
                joint_input,
                expert_side,
                handover_steps,
                frame_every,
                on_step=on_step,
            )
        res.sample_distance = probe.records
        return res
    space = policy.action_layout.space
    if getattr(env, "action_mode", space) != space:
        raise InvalidInputError(
            f"the policy acts in {space} but the env in {env.action_mode}: make the env with action_mode={space!r}"
        )
    obs, info = env.reset(seed=seed)
    policy.reset()
    policy.clear_steering()
    torch.manual_seed(seed)
    steering = steering or KeyboardSteering(
        env.embodiment,
        KeyboardSteeringConfig(action_space=space, escalation=policy.config.steering.escalation),
    )
    steering.reset()
    picked: set[str] = set()
    steered = steps = 0
    align: list = []
    frames: list = []
    tau = max(1, policy.config.steering.tau)
    joint_u = None
    if joint_input is not None:  # the same input every chunk: built once
        joint_u = torch.zeros(policy.action_dim)
        joint_u[list(joint_input.dims)] = joint_input.value
    terminated = truncated = False
    if expert_side is not None and handover_steps > 0:
        robot = sim_robot_of(env)
        expert = ScriptedExpert(
            env, robot.expert_config_class(left_prob=1.0 if expert_side == "left" else 0.0), seed=seed + 7919
        )
        expert.reset()
        for _ in range(handover_steps):
            a = expert.act()
            if hasattr(policy, "observe"):  # the policy sees these steps as its own past (smallflow_fc);
                # policy types without an observation history start fresh
                executed = (
                    policy.normalize_steering_action(torch.from_numpy(a)[None].float())
                    if policy.config.action_history
                    else None
                )
                policy.observe(pre(observation_batch(obs, env)), executed)
            obs, _, terminated, truncated, info = env.step(a)
            steps += 1
    fresh: list[bool] = []  # filled by the policy when it samples a chunk (steered or not) this step
    with policy.observe_chunks(lambda batch, actions, was_steered: fresh.append(was_steered)):
        while not (terminated or truncated):
            fresh.clear()
            if operator is not None:
                if steer_with_keys(policy, steering, env, operator(env, steps), tau) is not None:
                    steered += 1
            elif joint_input is not None:
                policy.set_steering(
                    joint_u, normalized=True, dims=list(joint_input.dims), signature=joint_input
                )
                steered += 1
            with torch.no_grad():
                action = post(policy.select_action(pre(observation_batch(obs, env))))
            if any(fresh):  # a fresh steered chunk
                align.append((steps, float(policy.last_steering_diagnostics.alignment.mean())))
            if frame_every and steps % frame_every == 0:
                frames.append((steps, env.render()))  # the scene camera (the SO-101's front one)
            action = action.squeeze(0).numpy()
            if on_step is not None:
                on_step(obs, action)
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            for name, (p, _) in env.objects().items():
                if p[2] > 0.04:
                    picked.add(name)
    policy.clear_steering()
    return EpisodeResult(
        seed,
        bool(info["is_success"]),
        info.get("reached", ""),
        sorted(picked),
        info.get("placed", ""),
        steps / env.control_hz,
        steered,
        align,
        frames,
    )


def summarize(results: list[EpisodeResult], objects=("block_left", "block_right")) -> dict:
    n = len(results)
    out = {"episodes": n, "success": sum(r.success for r in results)}
    for o in objects:
        short = o.removeprefix("block_")
        out[f"reached_{short}"] = sum(r.reached == o for r in results)
        out[f"picked_{short}"] = sum(o in r.picked for r in results)
        out[f"placed_{short}"] = sum(r.placed == short for r in results)
    out["mean_seconds"] = float(np.mean([r.seconds for r in results])) if results else 0.0
    recs = [rec for r in results for rec in r.sample_distance]
    if recs:  # over the steered chunks; over all chunks when nothing was steered
        steered = [d for s, d, _ in recs if s]
        out["sample_distance"] = float(np.mean(steered if steered else [d for _, d, _ in recs]))
    return out
