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

``--end_after_success_s S`` ends an episode once ``ceil(S * fps)`` of its frames have observed the
simulation's success, as a person pressing the right arrow in ``lerobot-record`` would (default:
run every episode for its full ``episode_time_s``, as ``lerobot-record`` does).
"""

from __future__ import annotations

import math

from lerobot_flowcontrol.core.errors import InvalidInputError

#: lerobot-record's name for a recording runner: the plugin's robots and teleop read their dataset
#: root and flags from the command line under it (``teleop.runner_args``).
RUNNER = "lerobot-record"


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


def make_counted_loop(end_after_success_s: float | None = None, progress=None):
    """A drop-in for ``lerobot_record.record_loop`` that steps by frame count, not by the clock.

    ``progress`` (a tqdm bar over episodes) advances once per recorded episode, with the
    successes so far.
    """
    from lerobot.teleoperators.teleoperator import Teleoperator
    from lerobot.utils.constants import ACTION, OBS_STR
    from lerobot.utils.feature_utils import build_dataset_frame

    state = {"episodes": 0, "successes": 0}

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
    ) -> None:
        if dataset is not None and dataset.fps != fps:
            raise ValueError(f"The dataset fps should be equal to requested fps ({dataset.fps} != {fps}).")
        _refuse_unsimulated(robot.name)
        if not isinstance(teleop, Teleoperator):
            raise InvalidInputError(
                "record-sim drives one teleoperator (e.g. --teleop.type=flowcontrol_keyboard); "
                f"got {type(teleop).__name__}"
            )
        if display_data:
            from lerobot.utils.visualization_utils import log_visualization_data
        hold = None if end_after_success_s is None else frames_per_episode(end_after_success_s, fps)
        frames_after_success = 0
        for _ in range(frames_per_episode(control_time_s or 0.0, fps)):
            if events["exit_early"]:
                events["exit_early"] = False
                break
            obs = robot.get_observation()
            # Counted on the observations (as the recorded next.success is): the episode keeps
            # `hold` frames in which the success can be seen.
            frames_after_success += int(robot.trial_success)
            obs_processed = robot_observation_processor(obs)
            act = teleop.get_action()
            act_processed = teleop_action_processor((act, obs))
            robot.send_action(robot_action_processor((act_processed, obs)))
            if dataset is not None:
                frame = {
                    **build_dataset_frame(dataset.features, obs_processed, prefix=OBS_STR),
                    **build_dataset_frame(dataset.features, act_processed, prefix=ACTION),
                    "task": single_task,
                }
                dataset.add_frame(frame)
            if display_data:
                log_visualization_data(
                    display_mode,
                    observation=obs_processed,
                    action=act_processed,
                    compress_images=display_compressed_images,
                )
            if hold is not None and dataset is not None and frames_after_success >= hold:
                break
        if dataset is not None:
            state["episodes"] += 1
            state["successes"] += int(robot.trial_success)
            if progress is not None:
                progress.update(1)
                progress.set_postfix(sim_success=f"{state['successes']}/{state['episodes']}")

    return counted_loop


def record_sim_main(argv: list[str]) -> None:
    """Run LeRobot's ``record()`` on ``argv`` (lerobot-record's own arguments) with the counted loop."""
    import sys

    from lerobot.scripts import lerobot_record
    from lerobot.utils.import_utils import register_third_party_plugins
    from tqdm import tqdm

    extra_flag = "--end_after_success_s"
    end_after = None
    rest: list[str] = []
    it = iter(argv)
    for a in it:
        if a == extra_flag:
            a = f"{extra_flag}={next(it, '')}"
        if a.startswith(extra_flag + "="):
            value = a.split("=", 1)[1]
            try:
                end_after = float(value)
            except ValueError:
                raise InvalidInputError(
                    f"{extra_flag} takes seconds, e.g. {extra_flag}=1.0; got {value!r}"
                ) from None
            if end_after < 0:
                raise InvalidInputError(f"{extra_flag} must be >= 0 seconds; got {end_after}")
            continue
        rest.append(a)
    if any(a in ("-h", "--help") for a in rest):
        print(__doc__)
    else:  # before anything connects
        _refuse_unsimulated(_flag(rest, "--robot.type"))
    episodes = _flag(rest, "--dataset.num_episodes")
    progress = tqdm(
        total=int(episodes) if episodes and episodes.isdigit() else None, unit="ep", desc="record-sim"
    )
    loop = lerobot_record.record_loop
    lerobot_record.record_loop = make_counted_loop(end_after, progress)
    # Under lerobot-record's name: the plugin's robots and teleop find their dataset root there.
    old_argv, sys.argv = sys.argv, [RUNNER, *rest]
    try:
        register_third_party_plugins()
        lerobot_record.record()
    finally:
        lerobot_record.record_loop = loop
        sys.argv = old_argv
        progress.close()


def _flag(argv: list[str], flag: str) -> str | None:
    from lerobot_flowcontrol.teleop.runner_args import flag_values

    return flag_values((flag,), [RUNNER, *argv]).get(flag)
