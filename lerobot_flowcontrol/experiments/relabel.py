"""``lerobot-flowcontrol relabel``: a policy's own grasps, labelled by the scripted expert (DAgger).

A policy trained on the expert's demos only ever saw the expert's states: over the object,
centred, going straight down. Where the policy's own descent starts off the object it has no
example of the correction, and goes straight down beside it (docs/smallflow-model-card.md, the
five_block traces). This command runs the policy in the sim, steered by a simulated operator if
asked, and writes the states it visits up to its first grasp, each with the expert's action for
that state, as a LeRobotDataset with make-demos' features, to train on beside the demos.

Each episode runs twice from the same seed:

1. the policy drives (and the operator steers), as in :func:`rollouts.run_episode`; the object it
   goes for is the one under the gripper (nearest in xy) when it first commands the gripper shut;
2. its executed actions are replayed exactly (the replay is checked against the first run's
   observations), and at every step the expert, planned for that object, says what it would do
   there: over the object or beside it, from wherever the policy brought the arm
   (:meth:`ScriptedExpert.skip_passed_approach`: it descends from where it is rather than climbing
   back to its own approach point).

The frames end at the policy's first close command, or when the expert would have lifted the object,
whichever is first: the rest of the episode follows from a grasp the expert did not make.
With ``label_misses``, a first close that lifts nothing (the object is not up within
``MISS_WINDOW_S``) is not the end: from the window's end on, the frames go on as an episode of their
own, labelled by the expert re-planned there (:meth:`ScriptedExpert.replan`: it opens and goes
back down onto the object), up to the policy's next close command after it has opened again, or
until the expert would lift. A policy trained only on states before its grasps never sees the
states a miss leads to, and so never retries. The window's own states are left out: there a miss
looks like a grasp about to lift, and "open again" would teach the policy to drop what it holds.
An episode whose policy never closes the gripper adds no frames. Per-episode facts go to
``meta/flowcontrol_episodes.jsonl``; Ctrl-C keeps every finished episode.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lerobot_flowcontrol.core.errors import FlowControlRuntimeError, InvalidInputError, OutputExistsError
from lerobot_flowcontrol.data.demos import demo_features
from lerobot_flowcontrol.data.steer_log import EPISODES_FILE
from lerobot_flowcontrol.sim.experts import ScriptedExpert
from lerobot_flowcontrol.sim.operators import LIFTED_Z, SKILLS, SimulatedOperator
from lerobot_flowcontrol.sim.robots import sim_robot_of
from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

from .rollouts import load_policy, policy_env_kwargs, run_episode

#: Tasks whose expert moves one chosen object of several alike: the object the policy goes for
#: can be given to it (two_block's and five_block's blocks, marker_bowl's markers).
TASKS = ("two_block", "five_block", "marker_bowl")
#: The expert's phases up to its grasp; a frame after them is one the policy's own grasp led to.
PRE_GRASP = ("approach", "descend", "grasp")
#: A close after which the object is not lifted within this time missed it (``label_misses``).
MISS_WINDOW_S = 1.5


def miss_window_steps(control_hz: float) -> int:
    """``MISS_WINDOW_S`` in control steps: the miss's frames start this many steps after the close."""
    return int(round(MISS_WINDOW_S * control_hz))


@dataclass
class RelabelConfig:
    policy: str  # a checkpoint directory (--policy.path's)
    out: str
    task: str = "five_block"
    episodes: int = 100
    seed: int = 900_000  # episode i runs env seed SEED + i (away from the demos' and the evaluations')
    gap_cm: int = 4  # five_block's
    operator: str | None = None  # a simulated operator's skill steering the policy; None: autonomous
    operator_seed: int = 7
    repo_id: str | None = None
    careful_place: bool = False  # the expert's options, as make-demos takes them
    careful_grasp: bool = False
    n_action_steps: int | None = None  # actions executed per chunk; None: the checkpoint's
    label_misses: bool = False  # go on labelling through a first grasp that lifts nothing
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise InvalidInputError(
                f"relabel gives the expert the object the policy went for; --task must be one of {TASKS}, "
                f"got {self.task!r}"
            )
        if self.episodes <= 0:
            raise InvalidInputError(f"--episodes must be positive, got {self.episodes}")
        if self.n_action_steps is not None and self.n_action_steps <= 0:
            raise InvalidInputError(f"--n-action-steps must be positive, got {self.n_action_steps}")
        if self.operator is not None and self.operator not in SKILLS:
            raise InvalidInputError(f"--operator must be one of {sorted(SKILLS)}, got {self.operator!r}")


def _closing(action: np.ndarray, layout, emb) -> bool:
    open_, closed = emb.gripper_range
    return abs(action[layout.gripper_dim] - closed) < abs(action[layout.gripper_dim] - open_)


def relabel_episode(
    policy, pre, post, env, seed: int, expert_config, operator=None, label_misses: bool = False
) -> tuple[list[list[dict]], dict]:
    """One episode: the policy's frames up to its first grasp, and with ``label_misses`` those after
    it when it missed (a second segment), with the expert's actions; and facts."""
    emb, layout = env.embodiment, env.action_layout
    robot = sim_robot_of(env)
    lifted_z = LIFTED_Z * robot.operator_scale
    window = miss_window_steps(emb.control_hz)
    states: list[np.ndarray] = []
    actions: list[np.ndarray] = []
    target: str | None = None  # the object under the gripper at the policy's first close command
    closed_at: int | None = None  # the step of that command
    missed: bool | None = None  # decided in the window after it (with label_misses)
    finder = None  # the expert, planned at run_episode's own reset (its first step)

    def on_step(obs, action):
        nonlocal target, closed_at, missed, finder
        if finder is None:
            finder = _planned_expert(env, expert_config, seed)
        # Recorded: up to the first close, and after it while a miss is possible (label_misses).
        if target is not None and (not label_misses or missed is False):
            return
        states.append(np.array(obs["agent_pos"], copy=True))
        actions.append(np.array(action, dtype=np.float32, copy=True))
        if target is None:
            if _closing(action, layout, emb):
                target, closed_at = finder.nearest_candidate(), len(states) - 1
        elif missed is None:
            if env.object_pose(target)[0][2] > lifted_z:
                missed = False
            elif len(states) - 1 - closed_at >= window:
                missed = True

    res = run_episode(policy, pre, post, env, seed, operator=operator, on_step=on_step)
    facts = {"seed": seed, "policy_success": res.success, "reached": res.reached, "placed": res.placed}
    if target is None:
        return [], {**facts, "target": None, "frames": 0}
    # An episode that ended inside the window did not lift the object by its end: a miss too.
    missed = (missed is not False) if label_misses else None  # None: not asked
    if not missed:
        del states[closed_at + 1 :], actions[closed_at + 1 :]
    # The same states again, from the same seed and the same actions, each labelled by the expert
    # planned for that object.
    obs, _ = env.reset(seed=seed)
    expert = _planned_expert(env, expert_config, seed)
    expert.retarget(target)
    grasp: list[dict] = []  # up to the first close
    miss: list[dict] = []  # from the window's end, once the close has missed
    reopened = False
    for i, (state, action) in enumerate(zip(states, actions, strict=True)):
        if not np.array_equal(obs["agent_pos"], state):
            raise FlowControlRuntimeError(
                f"seed {seed}: the replay of the policy's actions left its run at step {i}; the sim is not "
                "deterministic here, so its states cannot be relabelled"
            )
        # After a miss the policy still commands "closed" for a while: its next grasp starts
        # only once it has opened again.
        if i > closed_at:
            closing = _closing(action, layout, emb)
            reopened = reopened or not closing
            if reopened and closing:
                break
        if closed_at < i < closed_at + window:  # the window is left out (the module's docstring says why)
            obs = env.step(action)[0]
            continue
        if i == closed_at + window:  # from here the missed object is plainly still down
            expert.replan()
        expert.skip_passed_approach()
        label = expert.act()
        prev = obs
        obs, _, _, _, info = env.step(action)
        (grasp if i <= closed_at else miss).append(
            {
                "observation.state": prev["agent_pos"],
                "observation.environment_state": prev["environment_state"],
                "action": np.asarray(label, dtype=np.float32),
                "next.success": np.array([bool(info["is_success"])]),
                "task": env.task_description,
            }
        )
        if expert.phase not in PRE_GRASP:  # the expert would lift now
            break
    segments = [seg for seg in (grasp, miss) if seg]
    return segments, {
        **facts,
        "target": target,
        "frames": len(grasp) + len(miss),
        "closed_at": closed_at,
        "missed": missed,
        "miss_from": closed_at + window if miss else None,  # the step of the miss's first frame
        "miss_frames": len(miss),
    }


def _planned_expert(env, expert_config, seed: int):
    """The expert with its plan for the env's episode, from the env's state now."""
    expert = ScriptedExpert(env, expert_config, seed=seed + 7919)
    expert.reset()
    return expert


def relabel(cfg: RelabelConfig, progress: bool = True) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm import tqdm

    out = Path(cfg.out)
    if out.exists() and any(out.iterdir()):
        raise OutputExistsError(f"{out} already exists; choose another --out")
    policy, pre, post = load_policy(cfg.policy, device=cfg.device)
    if cfg.n_action_steps is not None:
        if cfg.n_action_steps > policy.config.chunk_size:
            raise InvalidInputError(
                f"--n-action-steps {cfg.n_action_steps} is more than the policy's chunk of {policy.config.chunk_size}"
            )
        policy.config.n_action_steps = cfg.n_action_steps
    kwargs = policy_env_kwargs(policy)
    if kwargs.get("obs_images"):
        raise InvalidInputError(
            "relabel writes state-only frames (it replays the policy's run without rendering); "
            f"{cfg.policy} reads cameras: relabel a state-only policy"
        )
    env = FlowControlPandaEnv(cfg.task, gap_cm=cfg.gap_cm, **kwargs)
    robot = sim_robot_of(env)
    expert_config = robot.expert_config_class(
        careful_place=cfg.careful_place, careful_grasp=cfg.careful_grasp
    )
    operator = SimulatedOperator(cfg.operator, seed=cfg.operator_seed) if cfg.operator else None
    features = demo_features(env, "none")
    ds = LeRobotDataset.create(
        repo_id=cfg.repo_id or f"local/flowcontrol_{cfg.task}_relabel",
        fps=env.embodiment.control_hz,
        features=features,
        root=out,
        robot_type=robot.dataset_robot_type,
        use_videos=False,
    )
    names = [o.name for o in env.layout.objects]
    stats = {"episodes": 0, "kept": 0, "frames": 0, "policy_success": 0, "misses_labelled": 0}
    side = out / EPISODES_FILE
    bar = tqdm(range(cfg.episodes), desc=f"relabel {cfg.task}", unit="ep", disable=not progress)
    try:
        for i in bar:
            seed = cfg.seed + i
            segments, facts = relabel_episode(
                policy, pre, post, env, seed, expert_config, operator, cfg.label_misses
            )
            first, miss_labelled = ds.meta.total_episodes, len(segments) > 1
            if segments:
                choice = np.array([names.index(facts["target"])])
                # The grasp, and the miss after it, each its own episode: the observation history
                # must not span the window left out between them.
                for seg in segments:
                    for f in seg:
                        ds.add_frame({**f, "expert.choice": choice})
                    ds.save_episode()
                stats["kept"] += 1
                stats["frames"] += facts["frames"]
            stats["episodes"] += 1
            stats["policy_success"] += facts["policy_success"]
            stats["misses_labelled"] += miss_labelled
            rec = {
                **facts,
                "kept": bool(segments),
                "episode_index": first if segments else None,
                "miss_episode_index": first + 1 if miss_labelled else None,
            }
            side.parent.mkdir(parents=True, exist_ok=True)
            with side.open("a") as fh:
                fh.write(json.dumps(rec) + "\n")
            bar.set_postfix(kept=stats["kept"], frames=stats["frames"])
    finally:
        bar.close()
        ds.finalize()
        env.close()
    (out / "meta" / "flowcontrol_relabel_config.json").write_text(json.dumps(asdict(cfg), indent=2))
    if not stats["kept"]:
        raise FlowControlRuntimeError(
            f"none of the {stats['episodes']} episodes closed the gripper, so nothing was relabelled; "
            "check the policy with reproduce_paper.py or lerobot-eval first"
        )
    return stats
