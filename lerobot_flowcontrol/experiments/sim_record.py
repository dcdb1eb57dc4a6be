"""``lerobot-flowcontrol record-sim``: ``lerobot-record`` faster than real time, for the simulated robots.

LeRobot's own ``record()`` runs: the dataset it creates (features from the robot and LeRobot's
default processors, ``robot_type``, fps, videos or images), its episodes and reset periods, the
"Recording episode N" log lines the plugin's robots and teleop start their trials from, resume,
re-record, ``save_episode`` and ``finalize``, and the steering log the keyboard teleop attaches
when it disconnects. The one function replaced, for the length of the call, is its control loop
(``lerobot_record.record_loop``, the same seam ``lerobot-flowcontrol train`` uses for
``lerobot-train``'s reader): it counts frames instead of keeping the clock, so an episode of
``--dataset.episode_time_s`` at ``--dataset.fps`` has ``ceil(episode_time_s * fps)`` frames, as
many as a loop that keeps time and keeps up gets, and the simulation runs as fast as the policy
can act. A real robot cannot be made faster than real time: the command refuses any robot that is
not one of the plugin's simulated robots.

``--end_after_success_s S`` ends an episode once ``ceil(S * fps)`` consecutive frames have observed
the simulation's success, as a person pressing the right arrow in ``lerobot-record`` would
(default: run every episode for its full ``episode_time_s``, as ``lerobot-record`` does). Nobody
can steer faster than real time, so the keys come from a scripted key source or a simulated
operator (both on the robot's ticks); a person's key source is refused.
"""

from __future__ import annotations

import math

from lerobot_flowcontrol.core.errors import InvalidInputError

#: lerobot-record's name for a recording runner: the plugin's robots and teleop read their dataset
#: root and flags from the command line under it (``teleop.runner_args``).
RUNNER = "lerobot-record"
SUCCESS_FLAG = "--end_after_success_s"
#: Key sources on the robot's ticks rather than the wall clock: they act the same at any speed.
CLOCK_FREE_KEY_SOURCES = ("scripted:", "operator:")


def frames_per_episode(control_time_s: float, fps: int) -> int:
    """The frames a clock-keeping ``record_loop`` gets in ``control_time_s``: it checks the elapsed
    time after each frame's wait, so the last frame is the first one at or past the end."""
    return max(0, math.ceil(control_time_s * fps - 1e-9))


def _refuse_unsimulated(robot_type: str | None) -> None:
    """A robot that is not one of the plugin's simulated robots is refused (by its type's name)."""
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim
    from lerobot_flowcontrol.robots.flowcontrol_so101_sim import FlowControlSO101Sim

    simulated = (FlowControlPandaSim.name, FlowControlSO101Sim.name)
    if robot_type not in simulated:
        raise InvalidInputError(
            f"record-sim runs the simulation faster than real time, and --robot.type={robot_type} is not "
            f"simulated: use --robot.type={' or '.join(simulated)}, or record a real robot with lerobot-record"
        )


def _refuse_clocked_inputs(argv: list[str]) -> None:
    """Inputs that keep the wall clock would see a faster-than-real-time episode differently than
    ``lerobot-record`` does: a person at a key source, or a trial restarted after a timeout."""
    keys = _flag(argv, "--teleop.key_source") or "auto"
    if not keys.startswith(CLOCK_FREE_KEY_SOURCES):
        raise InvalidInputError(
            f"record-sim runs faster than real time, so a person cannot steer it: --teleop.key_source={keys} "
            f"reads keys on the wall clock. Use a scripted key source or a simulated operator "
            f"({' or '.join(p + '...' for p in CLOCK_FREE_KEY_SOURCES)}), or record a person with lerobot-record"
        )
    if _flag(argv, "--robot.hold_after_end_s") not in (None, "null", "None"):
        raise InvalidInputError(
            "--robot.hold_after_end_s restarts a trial after wall-clock seconds; record-sim starts one per "
            "episode as lerobot-record does: leave it unset"
        )


def make_counted_loop(success_s: float | None = None, progress=None):
    """A drop-in for ``lerobot_record.record_loop`` that steps by frame count, not by the clock.

    ``success_s``: end an episode once that many seconds of consecutive frames have observed the
    sim's success. ``progress`` (a tqdm bar over episodes) advances once per recorded episode, with
    the successes so far.
    """
    from lerobot.datasets.image_writer import safe_stop_image_writer
    from lerobot.teleoperators.teleoperator import Teleoperator
    from lerobot.utils.constants import ACTION, OBS_STR
    from lerobot.utils.feature_utils import build_dataset_frame

    state = {"episodes": 0, "successes": 0}

    @safe_stop_image_writer  # as LeRobot's loop: a failure stops the image writer at once
    def counted_loop(
        robot,
        events: dict,
        fps: int,
        teleop_action_processor,
        robot_action_processor,
        robot_observation_processor,
        dataset=None,
        teleop=None,
        control_time_s: float | None = None,
        single_task: str | None = None,
        display_data: bool = False,
        display_mode: str = "rerun",
        display_compressed_images: bool = False,
        timer=None,  # LeRobot 0.7's wall-clock CycleTimer: nothing to pace or time in a counted loop
    ) -> None:
        if dataset is not None and dataset.fps != fps:
            raise ValueError(f"The dataset fps should be equal to requested fps ({dataset.fps} != {fps}).")
        if not isinstance(teleop, Teleoperator):
            raise InvalidInputError(
                "record-sim drives one teleoperator (e.g. --teleop.type=flowcontrol_keyboard); "
                f"got {type(teleop).__name__}"
            )
        if display_data:
            from lerobot.utils.visualization_utils import log_visualization_data
        success_frames_needed = None if success_s is None else frames_per_episode(success_s, fps)
        success_frames = 0
        for _ in range(frames_per_episode(control_time_s or 0.0, fps)):
            if events["exit_early"]:
                events["exit_early"] = False
                break
            obs = robot.get_observation()
            # Counted on the observations, as the recorded next.success is.
            success_frames = success_frames + 1 if robot.trial_success else 0
            obs_processed = robot_observation_processor(obs)
            if dataset is not None:
                observation_frame = build_dataset_frame(dataset.features, obs_processed, prefix=OBS_STR)
            act = teleop.get_action()
            act_processed = teleop_action_processor((act, obs))
            sent = robot.send_action(robot_action_processor((act_processed, obs)))
            # As LeRobot 0.7's loop: a robot that opts in records the command it sent after clamping.
            recorded_action = sent if getattr(robot, "record_sent_action", False) else act_processed
            if dataset is not None:
                action_frame = build_dataset_frame(dataset.features, recorded_action, prefix=ACTION)
                dataset.add_frame({**observation_frame, **action_frame, "task": single_task})
            if display_data:
                log_visualization_data(
                    display_mode,
                    observation=obs_processed,
                    action=recorded_action,
                    compress_images=display_compressed_images,
                )
            if dataset is not None and success_frames_needed and success_frames >= success_frames_needed:
                break
        if dataset is not None:
            state["episodes"] += 1
            state["successes"] += int(success_frames > 0)
            if progress is not None:
                progress.update(1)
                progress.set_postfix(sim_success=f"{state['successes']}/{state['episodes']}")

    return counted_loop


def _success_seconds(argv: list[str]) -> tuple[float | None, list[str]]:
    """``--end_after_success_s`` (seconds > 0) taken out of lerobot-record's arguments."""
    value, rest = None, []
    it = iter(argv)
    for a in it:
        if a == SUCCESS_FLAG:
            a = f"{SUCCESS_FLAG}={next(it, '')}"
        if not a.startswith(SUCCESS_FLAG + "="):
            rest.append(a)
            continue
        raw = a.split("=", 1)[1]
        try:
            value = float(raw)
        except ValueError:
            value = float("nan")
        if not math.isfinite(value) or value <= 0:
            raise InvalidInputError(f"{SUCCESS_FLAG} takes seconds > 0, e.g. {SUCCESS_FLAG}=1.0; got {raw!r}")
    return value, rest


def record_sim_main(argv: list[str]) -> None:
    """Run LeRobot's ``record()`` on ``argv`` (lerobot-record's own arguments) with the counted loop."""
    import sys

    from lerobot.scripts import lerobot_record
    from lerobot.utils.import_utils import register_third_party_plugins
    from tqdm import tqdm

    success_s, rest = _success_seconds(argv)
    if any(a in ("-h", "--help") for a in rest):
        print(__doc__)
        progress = None
    else:  # before anything connects
        robot_type = _flag(rest, "--robot.type")
        if robot_type is None:
            raise InvalidInputError("record-sim needs --robot.type on the command line (a simulated robot)")
        _refuse_unsimulated(robot_type)
        _refuse_clocked_inputs(rest)
        episodes = _flag(rest, "--dataset.num_episodes")
        progress = tqdm(
            total=int(episodes) if episodes and episodes.isdigit() else None, unit="ep", desc="record-sim"
        )
    loop = lerobot_record.record_loop
    lerobot_record.record_loop = make_counted_loop(success_s, progress)
    # Under lerobot-record's name: the plugin's robots and teleop find their dataset root there.
    old_argv, sys.argv = sys.argv, [RUNNER, *rest]
    try:
        register_third_party_plugins()
        lerobot_record.record()
    finally:
        lerobot_record.record_loop = loop
        sys.argv = old_argv
        if progress is not None:
            progress.close()


def _flag(argv: list[str], flag: str) -> str | None:
    from lerobot_flowcontrol.teleop.runner_args import flag_values

    return flag_values((flag,), [RUNNER, *argv]).get(flag)
