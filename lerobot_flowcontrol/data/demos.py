"""``lerobot-flowcontrol make-demos``: scripted-expert demonstrations as a LeRobotDataset (v3).

Features (``lerobot-train`` reads them directly):

- ``observation.images.scene`` / ``observation.images.wrist``: camera frames, stored as **video**
  (AV1/H.264 mp4 through LeRobot's encoder, ``--images video``, the default), as PNG images
  (``--images image``), or not at all (``--images none``, for state-only policies; much faster).
  Reading videos here needs ``video_backend="pyav"`` (``--dataset.video_backend=pyav`` for
  ``lerobot-train``) unless a system FFmpeg is installed for torchcodec.
- ``observation.state`` (7 joints + gripper), ``observation.environment_state`` (object poses and
  fixture xy), ``action`` (the *clean* expert action in ``--action-mode``: by default 7 joint
  velocities + gripper; ``ee_delta``: the TCP's 6-D change per control period + gripper).
- ``next.success`` (bool), ``expert.choice`` (int: index of the block/marker chosen, -1 if none).

Per-episode facts (seed, choice, success, steps) go to ``meta/flowcontrol_episodes.jsonl``, since
LeRobotDataset has no public API for extra episode columns. Only successful episodes are kept by
default; failed ones are counted and skipped. Ctrl-C keeps every finished episode: the dataset is
finalised on the way out, and ``--resume`` continues where it stopped.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lerobot_flowcontrol.core.errors import FlowControlRuntimeError, InvalidInputError, OutputExistsError
from lerobot_flowcontrol.sim.experts import run_expert_episode
from lerobot_flowcontrol.sim.robots import SIM_ROBOTS, sim_robot

from .steer_log import EPISODES_FILE

IMAGE_MODES = ("video", "image", "none")
# The expert's waypoint labels, in plan order (experts.ScriptedExpert._pick_place).
PHASES = ("approach", "descend", "grasp", "lift", "transit", "over_target", "lower", "release", "retreat")


@dataclass
class DemoConfig:
    task: str = "two_block"
    robot: str = "panda"  # panda | so101
    episodes: int = 100
    out: str = "outputs/demos/two_block"
    repo_id: str | None = None
    images: str = "video"
    image_size: int = 224
    seed: int = 0
    noise: float = 0.08
    push_prob: float = 0.0  # share of episodes with a sideways push (see experts.SidewaysPush)
    push_start_s: tuple[float, float] | None = None  # see experts.ExpertConfig.push_start_s
    retarget_phases: tuple[str, ...] | None = None  # see experts.ExpertConfig.retarget_phases
    push_retarget: str = "nearest"  # see experts.ExpertConfig.push_retarget
    gap_cm: int = 4
    left_prob: float = 0.15
    wrong_marker_prob: float = 0.47
    cup_order: str = "random"  # cup_stack: see experts.ExpertConfig.cup_order
    keep_failed: bool = False
    careful_place: bool = False  # blocks: the expert aims the held block at the hole and lowers slowly
    careful_grasp: bool = False  # the expert descends the last centimetres slowly and settles before closing
    # m: the expert starts down off the grasp point and corrects (experts.ExpertConfig.approach_jitter)
    approach_jitter: float = 0.0
    action_mode: str | None = None  # the env's (and the recorded action's) space; None: the robot's first
    # Keep each episode's frames only from the expert's first step in this phase on (e.g. "descend"),
    # less ``start_margin`` frames: adds executions of a mode without adding its choice to the data.
    start_phase: str | None = None
    start_margin: int = 6
    # Keep only each episode's first ``max_frames`` frames: more choices (and push recoveries) at the
    # data's own left/right ratio, without more of the rest of the task.
    max_frames: int | None = None
    resume: bool = False
    max_attempts_factor: float = 3.0


def demo_features(env, images: str) -> dict:
    """make-demos' dataset features for ``env`` with cameras stored as ``images``."""
    emb = env.embodiment
    action_space = env.action_mode
    # The Panda's state names predate the robot's feature names and stay as they were.
    state_names = list(emb.joints) + [emb.gripper] if env.robot == "panda" else emb.state_names
    feats = {}
    h, w = env.image_hw
    if images != "none":
        for cam in env.cameras:
            feats[f"observation.images.{cam}"] = {
                "dtype": images,
                "shape": (h, w, 3),
                "names": ["height", "width", "channels"],
            }
    feats["observation.state"] = {"dtype": "float32", "shape": (emb.state_dim,), "names": state_names}
    n_env = env.observation_space["environment_state"].shape[0]
    feats["observation.environment_state"] = {"dtype": "float32", "shape": (n_env,), "names": None}
    layout = emb.action_layout(action_space)
    feats["action"] = {"dtype": "float32", "shape": (layout.dim,), "names": list(layout.names)}
    feats["next.success"] = {"dtype": "bool", "shape": (1,), "names": None}
    feats["expert.choice"] = {"dtype": "int64", "shape": (1,), "names": None}
    return feats


def _choice_index(env, choice: dict) -> int:
    names = [o.name for o in env.layout.objects]
    key = choice.get("block") or choice.get("marker")
    if key is None:
        return -1
    prefix = "block_" if "block" in choice else "marker_"
    return names.index(prefix + key) if prefix + key in names else -1


def make_demos(cfg: DemoConfig, progress: bool = True) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm import tqdm

    if cfg.images not in IMAGE_MODES:
        raise InvalidInputError(f"--images must be one of {IMAGE_MODES}, got {cfg.images!r}")
    if cfg.episodes <= 0:
        raise InvalidInputError("--episodes must be positive")
    if cfg.start_phase is not None and cfg.start_phase not in PHASES:
        raise InvalidInputError(f"--start-phase must be one of {PHASES}, got {cfg.start_phase!r}")
    if cfg.max_frames is not None and cfg.max_frames <= 0:
        raise InvalidInputError(f"--max-frames must be positive, got {cfg.max_frames}")
    if cfg.start_phase is not None and cfg.max_frames is not None:
        raise InvalidInputError(
            "--start-phase and --max-frames keep opposite ends of an episode; pass one of them"
        )
    if cfg.robot not in SIM_ROBOTS:
        raise InvalidInputError(f"--robot must be one of {SIM_ROBOTS}, got {cfg.robot!r}")
    robot = sim_robot(cfg.robot)
    if cfg.task not in robot.task_names:
        raise InvalidInputError(
            f"the simulated {cfg.robot} has the tasks {robot.task_names}; got {cfg.task!r}"
        )
    if cfg.robot != "panda" and cfg.gap_cm != DemoConfig.gap_cm:
        raise InvalidInputError("--gap-cm is five_block's, a Panda task: leave it out with --robot so101")
    out = Path(cfg.out)
    repo_id = cfg.repo_id or f"local/flowcontrol_{cfg.task}"
    env_kwargs = {"image_size": cfg.image_size, "obs_images": cfg.images != "none"}
    if cfg.robot == "panda":
        env_kwargs["gap_cm"] = cfg.gap_cm
    if cfg.action_mode is not None:
        spaces = robot.env_class.embodiment.action_spaces
        if cfg.action_mode not in spaces:
            raise InvalidInputError(
                f"--action-mode {cfg.action_mode}: the simulated {cfg.robot} acts in {list(spaces)}"
            )
        env_kwargs["action_mode"] = cfg.action_mode
    env = robot.make_env(cfg.task, **env_kwargs)
    expert_cfg = robot.expert_config_class(
        left_prob=cfg.left_prob,
        wrong_marker_prob=cfg.wrong_marker_prob,
        careful_place=cfg.careful_place,
        careful_grasp=cfg.careful_grasp,
        approach_jitter=cfg.approach_jitter,
        cup_order=cfg.cup_order,
        push_start_s=cfg.push_start_s,
        retarget_phases=cfg.retarget_phases,
        push_retarget=cfg.push_retarget,
    )
    fps = env.embodiment.control_hz

    done_records: list[dict] = []
    if out.exists() and any(out.iterdir()):
        if not cfg.resume:
            raise OutputExistsError(
                f"{out} already exists; pass --resume to add episodes to it, or choose another --out"
            )
        side = out / EPISODES_FILE
        if side.is_file():
            done_records = [json.loads(line) for line in side.read_text().splitlines() if line.strip()]
        ds = LeRobotDataset.resume(repo_id, root=out)
        if ds.meta.info.get("fps") != fps or set(ds.features) < set(demo_features(env, cfg.images)):
            raise InvalidInputError(
                f"{out} holds a dataset with other features/fps; it cannot be resumed with these options"
            )
    else:
        ds = LeRobotDataset.create(
            repo_id=repo_id,
            fps=fps,
            features=demo_features(env, cfg.images),
            root=out,
            robot_type=robot.dataset_robot_type,
            use_videos=cfg.images == "video",
        )
    kept = sum(r["kept"] for r in done_records)
    attempt = max((r["attempt"] for r in done_records), default=-1) + 1
    max_attempts = attempt + int(cfg.max_attempts_factor * (cfg.episodes - kept)) + 1
    stats = {
        "kept": kept,
        "failed": sum(not r["success"] for r in done_records),
        "attempts": len(done_records),
    }
    bar = tqdm(
        total=cfg.episodes, initial=kept, desc=f"make-demos {cfg.task}", unit="ep", disable=not progress
    )
    side_file = out / EPISODES_FILE
    try:
        while kept < cfg.episodes and attempt < max_attempts:
            seed = cfg.seed + attempt
            frames, result = _record_episode(
                robot, env, seed, expert_cfg, cfg.noise, cfg.images != "none", cfg.push_prob
            )
            first = 0
            if cfg.start_phase is not None:
                hits = [i for i, ph in enumerate(result["phases"]) if ph == cfg.start_phase]
                first = max(0, hits[0] - cfg.start_margin) if hits else len(frames)
                frames = frames[first:]
            if cfg.max_frames is not None:
                frames = frames[: cfg.max_frames]
            keep = bool(frames) and (result["success"] or cfg.keep_failed)
            if keep:
                for f in frames:
                    ds.add_frame(f)
                ds.save_episode()
                kept += 1
                bar.update(1)
            else:
                stats["failed"] += 1
            rec = {
                "attempt": attempt,
                "seed": seed,
                "success": result["success"],
                "kept": keep,
                "episode_index": ds.meta.total_episodes - 1 if keep else None,
                "steps": result["steps"],
                "first_step": first,
                "choice": result["choice"],
                "push": result.get("push"),
                **{k: v for k, v in result["info"].items() if isinstance(v, (str, bool, int))},
            }
            side_file.parent.mkdir(parents=True, exist_ok=True)
            with side_file.open("a") as fh:
                fh.write(json.dumps(rec) + "\n")
            stats["attempts"] += 1
            attempt += 1
            bar.set_postfix(failed=stats["failed"])
    finally:
        bar.close()
        ds.finalize()
        env.close()
    stats["kept"] = kept
    (out / "meta" / "flowcontrol_demo_config.json").write_text(json.dumps(asdict(cfg), indent=2))
    if kept < cfg.episodes:
        raise FlowControlRuntimeError(
            f"only {kept} of {cfg.episodes} episodes succeeded after {stats['attempts']} attempts; "
            f"the kept ones are in {out} (use --resume to continue)"
        )
    return stats


def _record_episode(
    robot,
    env,
    seed: int,
    expert_cfg,
    noise: float,
    images: bool,
    push_prob: float = 0.0,
):
    frames: list[dict] = []

    def on_step(obs, action, info):
        frame = {
            "observation.state": obs["agent_pos"],
            "observation.environment_state": obs["environment_state"],
            "action": np.asarray(action, dtype=np.float32),
            "next.success": np.array([bool(info["is_success"])]),
            "task": env.task_description,
        }
        if images:
            for cam, img in obs["pixels"].items():
                frame[f"observation.images.{cam}"] = img
        frames.append(frame)

    result = run_expert_episode(env, seed, expert_cfg, noise=noise, on_step=on_step, push_prob=push_prob)
    choice = np.array([_choice_index(env, result["choice"])])  # known once the expert has planned
    for f in frames:
        f["expert.choice"] = choice
    return frames, result
