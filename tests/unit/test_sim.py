"""The MuJoCo simulation: tasks, success tests, experts, and its LeRobot / gymnasium faces."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch

from lerobot_flowcontrol.embodiment import PANDA
from lerobot_flowcontrol.sim.experts import ExpertConfig, ScriptedExpert, run_expert_episode
from lerobot_flowcontrol.sim.lerobot_env import FlowControlPandaEnvConfig
from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv
from lerobot_flowcontrol.sim.tasks import BOWL_HEIGHT, HOLE_HEIGHT, TASKS

CONTROL_HZ = FlowControlPandaEnv.control_hz

BIN = Path(sys.executable).parent


def _place(env: FlowControlPandaEnv, name: str, pos, quat=(1, 0, 0, 0)) -> None:
    a = env._obj_qadr[name]
    env.data.qpos[a : a + 3] = pos
    env.data.qpos[a + 3 : a + 7] = quat
    d = env._obj_dadr[name]
    env.data.qvel[d : d + 6] = 0
    mujoco.mj_forward(env.model, env.data)


def _settle(env, steps=10):
    info = None
    for _ in range(steps):
        _, _, _, _, info = env.step(np.r_[np.zeros(7), 0.0])
    return info


@pytest.mark.parametrize("task", TASKS)
def test_reset_is_seeded_and_deterministic(task):
    env = FlowControlPandaEnv(task, obs_images=False)
    a, info_a = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a["environment_state"], b["environment_state"])
    assert not np.allclose(a["environment_state"], c["environment_state"])
    assert a["agent_pos"].shape == (8,) and env.action_space.shape == (8,)
    assert info_a["is_success"] is False


@pytest.mark.parametrize(
    "task,gap", [("two_block", 4), ("five_block", 4), ("five_block", 0), ("marker_bowl", 4), ("cup_stack", 4)]
)
def test_scripted_expert_succeeds(task, gap):
    env = FlowControlPandaEnv(task, obs_images=False, gap_cm=gap)
    cfg = ExpertConfig(wrong_marker_prob=0.0)
    for seed in (11, 12):
        r = run_expert_episode(env, seed=seed, config=cfg, noise=0.05)
        assert r["success"], (task, seed, r)
        assert r["steps"] < env._max_episode_steps


def test_expert_choices_follow_the_config():
    env = FlowControlPandaEnv("two_block", obs_images=False)
    left = run_expert_episode(env, seed=1, config=ExpertConfig(left_prob=1.0))
    right = run_expert_episode(env, seed=1, config=ExpertConfig(left_prob=0.0))
    assert left["info"]["placed"] == "left" and left["info"]["reached"] == "block_left"
    assert right["info"]["placed"] == "right"
    env = FlowControlPandaEnv("marker_bowl", obs_images=False)
    wrong = run_expert_episode(env, seed=2, config=ExpertConfig(wrong_marker_prob=1.0))
    assert wrong["choice"]["marker"] != "red" and not wrong["success"]
    env = FlowControlPandaEnv("five_block", obs_images=False)
    env.reset(seed=5)
    r = run_expert_episode(env, seed=5)
    assert r["choice"]["block"] == env.facts["correct_color"] and r["success"]


def test_cup_order_index_stacks_in_the_observations_order():
    """cup_order="index": cup_1 on cup_0, then cup_2, on every seed; "random" draws the order."""
    env = FlowControlPandaEnv("cup_stack", obs_images=False)
    orders = set()
    for seed in range(6):
        env.reset(seed=seed)
        idx = ScriptedExpert(env, ExpertConfig(cup_order="index"), seed=seed).reset()["order"]
        assert idx == ["cup_0", "cup_1", "cup_2"]
        env.reset(seed=seed)
        orders.add(tuple(ScriptedExpert(env, ExpertConfig(), seed=seed).reset()["order"]))
    assert len(orders) > 1
    with pytest.raises(ValueError, match="cup_order"):
        ExpertConfig(cup_order="nearest")


def test_doing_nothing_or_the_wrong_thing_fails():
    env = FlowControlPandaEnv("two_block", obs_images=False, max_episode_steps=30)
    env.reset(seed=0)
    truncated = False
    for _ in range(30):
        _, _, terminated, truncated, info = env.step(np.r_[np.full(7, 0.3), 0.0])
        assert not info["is_success"]
        if terminated:
            break
    assert truncated or info["failed"]


def test_two_block_success_test_rejects_near_misses():
    env = FlowControlPandaEnv("two_block", obs_images=False)
    env.reset(seed=0)
    hx, hy = env.fixtures["hole"]
    _place(env, "block_left", (hx + 0.045, hy, 0.01))  # just outside the ring
    assert not _settle(env)["is_success"]
    _place(env, "block_left", (hx + 0.025, hy, HOLE_HEIGHT + 0.011))  # resting on a wall
    info = _settle(env, 3)
    assert not info["is_success"]
    _place(env, "block_left", (hx + 0.004, hy - 0.003, 0.011))  # in the hole
    info = _settle(env, 3)
    assert info["is_success"] and info["placed"] == "left"


def test_marker_bowl_and_five_block_need_the_right_object():
    env = FlowControlPandaEnv("marker_bowl", obs_images=False)
    env.reset(seed=0)
    bx, by = env.fixtures["bowl"]
    _place(env, "marker_black", (bx, by, 0.02))
    info = _settle(env)
    assert not info["is_success"] and info["failed"]  # a wrong marker in the bowl fails the trial
    env.reset(seed=0)
    _place(env, "marker_red", (bx + 0.09, by, 0.01))  # beside the bowl
    assert not _settle(env)["is_success"]
    _place(env, "marker_red", (bx, by, BOWL_HEIGHT / 2))
    assert _settle(env)["is_success"]
    env = FlowControlPandaEnv("five_block", obs_images=False, gap_cm=2)
    env.reset(seed=1)
    correct = env.facts["correct_color"]
    other = next(c for c in ("red", "black", "yellow", "blue", "green") if c != correct)
    hx, hy = env.fixtures["hole"]
    _place(env, f"block_{other}", (hx, hy, 0.011))
    assert not _settle(env)["is_success"]
    _place(env, f"block_{correct}", (hx, hy + 0.45, 0.011))  # far away: still not placed
    assert not _settle(env, 2)["is_success"]


def test_cup_stack_success_requires_three_nested_upright_cups():
    env = FlowControlPandaEnv("cup_stack", obs_images=False)
    env.reset(seed=0)
    objs = env.objects()
    base = objs["cup_0"][0]
    _place(env, "cup_1", (base[0], base[1], 0.05))
    info = _settle(env, 20)
    assert not info["is_success"] and info["stacked"] == 2
    _place(env, "cup_2", (base[0], base[1], 0.1))
    info = _settle(env, 25)
    assert info["is_success"] and info["stacked"] == 3
    env.reset(seed=0)
    tilted = (np.cos(0.6), np.sin(0.6), 0, 0)  # tipped over by ~70 degrees
    _place(env, "cup_1", (base[0], base[1], 0.05), tilted)
    assert not _settle(env, 5)["is_success"]


def test_joint_velocity_action_integrates_into_the_servo_target():
    env = FlowControlPandaEnv("two_block", obs_images=False)
    env.reset(seed=0)
    q0 = env.q.copy()
    for _ in range(CONTROL_HZ):  # 1 s at 0.2 rad/s on joint 1
        env.step(np.r_[0.2, np.zeros(6), 0.0])
    assert abs((env.q - q0)[0] - 0.2) < 0.02
    assert np.abs((env.q - q0)[1:]).max() < 0.01
    env = FlowControlPandaEnv("two_block", obs_images=False, action_mode="joint_position")
    env.reset(seed=0)
    target = q0 + 0.1
    for _ in range(CONTROL_HZ):
        env.step(np.r_[target, 0.0])
    np.testing.assert_allclose(env.q, target, atol=0.01)


def test_mujoco_and_pinocchio_kinematics_agree():
    env = FlowControlPandaEnv("two_block", obs_images=False)
    env.reset(seed=0)
    kin = PANDA.kinematics()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = np.clip(env.q + rng.uniform(-0.5, 0.5, 7), kin.q_low, kin.q_high)
        env.data.qpos[env._arm_qadr] = q
        mujoco.mj_forward(env.model, env.data)
        p, R = kin.fk(q)
        np.testing.assert_allclose(env.tcp_pos, p, atol=1e-9)
        np.testing.assert_allclose(env.tcp_rot, R, atol=1e-9)


def test_images_and_gym_registration():
    env = gym.make("gym_flowcontrol_panda/two_block", image_size=(48, 64))
    obs, _ = env.reset(seed=0)
    assert obs["pixels"]["scene"].shape == (48, 64, 3) and obs["pixels"]["wrist"].dtype == np.uint8
    assert obs["pixels"]["scene"].std() > 5  # something was rendered
    assert env.unwrapped.metadata["render_fps"] == CONTROL_HZ
    assert env.unwrapped.task_description == "put the block in the hole"


def test_bad_options_fail_clearly():
    with pytest.raises(ValueError, match="unknown task"):
        FlowControlPandaEnv("three_block")
    with pytest.raises(ValueError, match="gap"):
        FlowControlPandaEnv("five_block", gap_cm=3)
    with pytest.raises(ValueError, match="image_size"):
        FlowControlPandaEnv("two_block", image_size=0)
    with pytest.raises(ValueError, match="--env.task"):
        FlowControlPandaEnvConfig(task="nope")
    with pytest.raises(ValueError, match="--env.gap_cm"):
        FlowControlPandaEnvConfig(task="five_block", gap_cm=1)
    with pytest.raises(ValueError, match="image_size"):
        FlowControlPandaEnvConfig(image_size=0)
    env = FlowControlPandaEnv("two_block", obs_images=False)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="8 entries"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.r_[np.nan, np.zeros(7)])


def test_env_config_features_match_the_env():
    cfg = FlowControlPandaEnvConfig(task="five_block", image_size=64)
    env = FlowControlPandaEnv("five_block", image_size=64)
    obs, _ = env.reset(seed=0)
    assert cfg.features["environment_state"].shape == obs["environment_state"].shape
    assert cfg.features["observation.images.scene"].shape == obs["pixels"]["scene"].shape
    assert cfg.features_map["agent_pos"] == "observation.state"


def test_make_demos_start_phase_and_max_frames_crop_episodes(tmp_path):
    """--start-phase keeps each episode from the expert's descent on (less the history margin);
    --max-frames keeps its first frames only."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_flowcontrol.data.demos import DemoConfig, make_demos

    full = DemoConfig(
        task="two_block", episodes=2, out=str(tmp_path / "full"), images="none", left_prob=1.0, seed=5
    )
    make_demos(full, progress=False)
    make_demos(
        DemoConfig(**{**full.__dict__, "out": str(tmp_path / "crop"), "start_phase": "descend"}),
        progress=False,
    )
    a = LeRobotDataset("local/a", root=tmp_path / "full")
    b = LeRobotDataset("local/b", root=tmp_path / "crop")
    recs = [
        json.loads(line)
        for line in (tmp_path / "crop" / "meta" / "flowcontrol_episodes.jsonl").read_text().splitlines()
    ]
    for ep in range(2):
        first = recs[ep]["first_step"]
        assert first > 10  # the approach (where the block is chosen) is gone
        fa = a.meta.episodes[ep]["dataset_from_index"]
        fb, tb = b.meta.episodes[ep]["dataset_from_index"], b.meta.episodes[ep]["dataset_to_index"]
        assert tb - fb == recs[ep]["steps"] - first
        # Same seed, same expert: the kept frames are the full episode's frames from `first` on.
        assert torch.equal(b[fb]["observation.state"], a[fa + first]["observation.state"])
        assert torch.equal(b[tb - 1]["action"], a[fa + recs[ep]["steps"] - 1]["action"])
    with pytest.raises(ValueError, match="--start-phase"):
        make_demos(
            DemoConfig(**{**full.__dict__, "out": str(tmp_path / "bad"), "start_phase": "fly"}),
            progress=False,
        )
    # --max-frames keeps the other end: the first N frames, the same as the full episode's.
    make_demos(
        DemoConfig(**{**full.__dict__, "out": str(tmp_path / "head"), "max_frames": 20}), progress=False
    )
    c = LeRobotDataset("local/c", root=tmp_path / "head")
    assert c.meta.total_frames == 2 * 20
    for ep in range(2):
        fa, fc = a.meta.episodes[ep]["dataset_from_index"], c.meta.episodes[ep]["dataset_from_index"]
        assert c.meta.episodes[ep]["dataset_to_index"] - fc == 20
        assert torch.equal(c[fc + 19]["action"], a[fa + 19]["action"])
        assert torch.equal(c[fc]["expert.choice"], a[fa]["expert.choice"])
    with pytest.raises(ValueError, match="--max-frames"):
        make_demos(
            DemoConfig(**{**full.__dict__, "out": str(tmp_path / "bad2"), "max_frames": 0}), progress=False
        )


def _mean_at_phase(env, config, phase, probe, seeds=range(3), **kw) -> float:
    """``probe()`` at the first step of the expert's ``phase``, averaged over successful demos."""
    values = []
    for seed in seeds:
        trace = []
        r = run_expert_episode(env, seed, config, on_step=lambda *_, t=trace: t.append(probe()), **kw)
        assert r["success"], (config, seed)
        values.append(trace[r["phases"].index(phase)])
    return float(np.mean(values))


def test_careful_place_puts_the_block_on_the_hole_centre():
    """--careful-place: at release the held block is over the hole's centre (the default aims the
    TCP, so the grasp offset remains), and the demo still succeeds."""
    env = FlowControlPandaEnv("two_block", obs_images=False)

    def held_off_hole():
        held = max(env.objects().values(), key=lambda v: v[0][2])[0]
        return np.linalg.norm(held[:2] - np.asarray(env.fixtures["hole"]))

    err = {
        careful: _mean_at_phase(
            env, ExpertConfig(careful_place=careful), "release", held_off_hole, noise=0.08
        )
        for careful in (False, True)
    }
    assert err[True] < 0.002 and err[True] < 0.5 * err[False], err


def test_careful_grasp_closes_lower_and_its_retry_replans_the_whole_pick():
    """--careful-grasp: the gripper starts closing with the TCP lower than after a full-speed
    descent (the marker is 1.6 cm tall). A grasp that loses the marker is planned again from the
    approach: the pick now has one waypoint more, and a retry that assumed the old count resumed
    mid-plan."""
    env = FlowControlPandaEnv("marker_bowl", obs_images=False)
    close_z = {
        careful: _mean_at_phase(
            env,
            ExpertConfig(wrong_marker_prob=0.0, careful_grasp=careful),
            "grasp",
            lambda: float(env.tcp_pos[2]),
        )
        for careful in (False, True)
    }
    assert close_z[True] < close_z[False] - 0.001, close_z

    env.reset(seed=0)
    expert = ScriptedExpert(env, ExpertConfig(wrong_marker_prob=0.0, careful_grasp=True), seed=0)
    expert.reset()
    plan = [w.label for w in expert.plan]
    start = env.objects()["marker_red"][0].copy()
    dropped = False
    for _ in range(600):
        env.step(expert.act())
        if not dropped and env.objects()["marker_red"][0][2] > 0.05:  # lifted: take it out of the hand
            _place(env, "marker_red", start + [0.0, 0.0, 0.002])
            dropped = True
        if expert.done:
            break
    assert dropped and expert.retries == 1 and env.evaluate()["is_success"]
    assert [w.label for w in expert.plan] == plan


def test_approach_jitter_starts_the_descent_off_the_block_and_still_grasps_it_centred():
    """--approach-jitter: five_block's expert plans its approach point off the grasp point by up
    to the jitter in x and y (exactly over it without), corrects on the way down, so it still
    closes centred on its block and the demo succeeds."""
    env = FlowControlPandaEnv("five_block", obs_images=False, gap_cm=4)
    offsets = {}
    for j in (0.0, 0.024):
        offsets[j] = []
        for seed in range(5):
            env.reset(seed=seed)
            expert = ScriptedExpert(env, ExpertConfig(approach_jitter=j), seed=seed)
            expert.reset()
            approach, descend = expert.plan[0], expert.plan[1]
            assert (approach.label, descend.label) == ("approach", "descend")
            offsets[j].append(approach.pos[:2] - descend.pos[:2])
    assert np.abs(offsets[0.0]).max() == 0.0
    assert np.abs(offsets[0.024]).max() <= 0.024 and np.linalg.norm(offsets[0.024], axis=1).mean() > 0.008

    def off_block():
        block = env.objects()[f"block_{env.facts['correct_color']}"][0]
        return float(np.linalg.norm(block[:2] - env.tcp_pos[:2]))

    close = _mean_at_phase(env, ExpertConfig(approach_jitter=0.024), "grasp", off_block, range(2))
    assert close < 0.006, close
    with pytest.raises(ValueError, match="metres"):
        ExpertConfig(approach_jitter=0.2)


def test_careful_grasp_and_approach_jitter_are_refused_for_the_so101_expert():
    from lerobot_flowcontrol.core.errors import InvalidInputError
    from lerobot_flowcontrol.sim.robots.so101 import SO101ExpertConfig

    with pytest.raises(InvalidInputError, match="--careful-grasp"):
        SO101ExpertConfig(careful_grasp=True)
    with pytest.raises(InvalidInputError, match="--approach-jitter"):
        SO101ExpertConfig(approach_jitter=0.01)


def test_cup_operator_with_every_cup_up_by_the_hand_presses_nothing():
    """cup_stack: a lifted stack (every cup high and under the TCP) leaves the operator no base to
    aim at; it holds no arrow instead of failing (it raised a KeyError mid-episode)."""
    from lerobot_flowcontrol.sim.operators import SimulatedOperator

    env = FlowControlPandaEnv("cup_stack", obs_images=False)
    env.reset(seed=0)
    tcp = env.tcp_pos
    for i, name in enumerate(("cup_0", "cup_1", "cup_2")):
        _place(env, name, (tcp[0], tcp[1], 0.08 + 0.036 * i))
    op = SimulatedOperator("average", seed=1)
    keys = [op(env, step) for step in range(20)]
    assert not any(np.any(k.direction) for k in keys)  # (it may mark the success)


def test_a_push_retargets_only_in_the_configured_phases():
    """retarget_phases gates the change of target; push_start_s moves the push's window; bad values
    are refused with the allowed ones."""
    env = FlowControlPandaEnv("marker_bowl", obs_images=False)

    def expert_in_descend(phases):
        env.reset(seed=3)
        ex = ScriptedExpert(env, ExpertConfig(wrong_marker_prob=0.0, retarget_phases=phases), seed=3)
        ex.reset()
        while ex.phase != "descend":
            env.step(ex.act())
        # Over red and going down; pretend the plan is for the marker furthest away, so the one
        # nearest the TCP (red) is another than the plan's.
        far = max(
            (f"marker_{c}" for c in ("black", "blue")),
            key=lambda n: float(np.linalg.norm(env.object_pose(n)[0][:2] - env.tcp_pos[:2])),
        )
        k = ex.k
        ex.plan = ex._pick_place(far, env.fixtures["bowl"], kind="marker")
        ex.k = k
        assert ex.phase == "descend"
        return ex, far

    ex, far = expert_in_descend(("approach",))
    assert not ex.retarget_nearest() and ex.phase == "descend"
    ex, far = expert_in_descend(("approach", "descend"))
    assert ex.retarget_nearest()
    assert ex.choice == {"marker": "red", "retargeted_from": far.removeprefix("marker_")}
    assert ex.phase == "approach" and ex.plan[0].obj == "marker_red"

    cfg = ExpertConfig(push_start_s=(1.0, 2.0))
    assert cfg.push_start_steps(CONTROL_HZ, (0, 25)) == (CONTROL_HZ, 2 * CONTROL_HZ)
    assert ExpertConfig().push_start_steps(CONTROL_HZ, (0, 25)) == (0, 25)
    starts = set()
    for seed in range(12):
        r = run_expert_episode(env, seed=seed, config=cfg, push_prob=1.0)
        starts.add(r["push"][0])
    assert min(starts) >= CONTROL_HZ and max(starts) <= 2 * CONTROL_HZ and len(starts) > 1
    with pytest.raises(ValueError, match="before the transit"):
        ExpertConfig(retarget_phases=("transit",))
    with pytest.raises(ValueError, match="push_start_s"):
        ExpertConfig(push_start_s=(2.0, 1.0))


def test_the_operator_lines_a_held_cup_up_to_what_nesting_needs():
    """cup_stack's place_aim_m: with a cup in hand 2 cm off the stack (nesting needs 1.5 cm), the
    operator still steers, aiming with the held cup; within 1 cm it lets go. A block held 2 cm off
    the hole is left alone: the other tasks keep the operator's 3 cm release radius at the TCP."""
    from lerobot_flowcontrol.sim.operators import SimulatedOperator
    from lerobot_flowcontrol.sim.tasks import NEST_XY

    def keys(task, held, goal_off_m, in_hand_off_m=0.0):
        env = FlowControlPandaEnv(task, obs_images=False)
        env.reset(seed=0)
        op = SimulatedOperator("average", target="left")
        op.hz, op.scale = env.control_hz, 1.0
        op.reset()
        tcp0 = np.array([0.5, 0.0, 0.12])
        goal = np.array([0.5 + 0.03, goal_off_m])  # ahead of the motion, off to one side
        for k in range(8):  # the TCP moving along +x at 4.5 cm/s, the held object under it
            tcp = tcp0 + [0.003 * k, 0.0, 0.0]
            objs = {n: np.array([0.3, -0.3, 0.0]) for n in env.objects()}
            objs[held] = tcp + [0.0, in_hand_off_m, -0.03]
            if task == "cup_stack":
                objs["cup_0"] = np.array([*goal, 0.0])
            else:
                env.fixtures["hole"] = np.array([*goal, 0.0])
            op.seen.append({"tcp": tcp, "objects": objs, "success": False})
        return op._decide(env, len(op.seen) - 1)

    assert NEST_XY == 0.015 and keys("cup_stack", "cup_1", 0.02)  # 2 cm off the stack: steer
    assert not keys("cup_stack", "cup_1", 0.005)  # lined up: let go
    assert keys("cup_stack", "cup_1", 0.005, in_hand_off_m=-0.015)  # the cup, not the TCP, is aimed
    assert not keys("two_block", "block_left", 0.02)  # a hole forgives: the 3 cm radius at the TCP


def test_a_push_toward_another_block_means_it_as_soon_as_it_shows():
    """push_retarget="toward": a push toward the other block retargets (in the configured phases)
    PUSH_VISIBLE_S into it, even when it would not end nearer that block; a push outward keeps the
    target. The default ("nearest") is unchanged; a bad value is refused with the allowed ones."""
    from lerobot_flowcontrol.sim.experts import PUSH_VISIBLE_S

    env = FlowControlPandaEnv("two_block", obs_images=False)

    def expert_in(phase, phases=("approach", "descend")):
        return _right_block_expert_at(env, 5, phases, lambda ex: ex.phase == phase)

    ex = expert_in("descend")  # over the right block, going down
    to_left = float(np.sign(env.object_pose("block_left")[0][1] - env.tcp_pos[1]))
    assert ex.nearest_candidate() == "block_right" and not ex.retarget_nearest()
    assert not ex.retarget_toward(-to_left) and ex.plan[0].obj == "block_right"
    assert ex.retarget_toward(to_left)
    assert ex.choice == {"block": "left", "retargeted_from": "right"} and ex.phase == "approach"
    assert not expert_in("descend", phases=("approach",)).retarget_toward(to_left)

    # Through the episode runner: every switch goes the push's way, at the step the push shows.
    late = ExpertConfig(
        left_prob=0.0,
        push_start_s=(1.0, 3.0),
        retarget_phases=("approach", "descend"),
        push_retarget="toward",
    )
    switched_from = []
    for seed in range(12):
        r = run_expert_episode(env, seed=seed, config=late, push_prob=1.0)
        if r["choice"].get("retargeted_from"):
            t0, t1, v = r["push"]
            assert np.sign(v) == to_left and r["choice"]["block"] == "left"
            shown = min(t0 + round(PUSH_VISIBLE_S * CONTROL_HZ), t1)
            assert r["phases"][shown + 1] == "approach"  # re-planned from the approach at that step
            switched_from.append(r["phases"][shown])
    assert "descend" in switched_from  # a late push, already going down, still changes the block
    assert ExpertConfig().push_retarget == "nearest"
    with pytest.raises(ValueError, match="toward"):
        ExpertConfig(push_retarget="always")


def _right_block_expert_at(env, seed: int, phases, ready) -> ScriptedExpert:
    """A "toward" expert going for the right block, stepped from reset until ``ready(expert)``."""
    env.reset(seed=seed)
    cfg = ExpertConfig(left_prob=0.0, retarget_phases=phases, push_retarget="toward")
    ex = ScriptedExpert(env, cfg, seed=seed)
    ex.reset()
    while not ready(ex):
        env.step(ex.act())
    return ex


@pytest.mark.parametrize("robot", ["panda", "so101"])
def test_a_push_after_the_grasp_puts_the_block_back_and_goes_for_the_other(robot):
    """retarget_phases with grasp / lift: a push toward the other block with one in the gripper
    sets it down where the arm is, opens, rises and places the other; the one put back stays on the
    table near where it was picked. Without those phases the same push is undone."""
    from lerobot_flowcontrol.sim.robots import sim_robot
    from lerobot_flowcontrol.sim.scene import BLOCK_HALF
    from lerobot_flowcontrol.sim.tasks import TwoBlock

    env = sim_robot(robot).make_env("two_block", obs_images=False)

    def lifted(phases):
        return _right_block_expert_at(
            env,
            2,
            phases,
            lambda ex: ex.phase == "lift" and env.object_pose("block_right")[0][2] >= BLOCK_HALF + 0.01,
        )

    ex = lifted(("approach", "descend"))
    to_left = float(np.sign(env.object_pose("block_left")[0][1] - env.tcp_pos[1]))
    assert not ex.retarget_toward(to_left) and ex.plan[0].obj == "block_right"

    ex = lifted(("approach", "descend", "grasp", "lift"))
    picked_at = env.object_pose("block_right")[0][:2].copy()
    assert ex.retarget_toward(to_left)
    assert ex.choice == {"block": "left", "retargeted_from": "right"} and ex.phase == "put_back"
    seen, info = [], {}
    for _ in range(40 * env.control_hz):
        seen.append(ex.phase)
        _, _, terminated, _, info = env.step(ex.act())
        if terminated or ex.done:
            break
    assert (
        seen.index("approach") > seen.index("put_back") and "put_back" not in seen[seen.index("approach") :]
    )
    assert info["is_success"] and TwoBlock.in_hole(env.object_pose("block_left")[0], env.fixtures["hole"])
    right = env.object_pose("block_right")[0]
    assert abs(right[2] - BLOCK_HALF) < 0.005 and np.linalg.norm(right[:2] - picked_at) < 0.03


@pytest.mark.slow  # 16 closed-loop expert episodes: in `make test`, not the unit loop
def test_five_block_pushes_retarget_only_when_phases_are_given():
    """five_block's pushes returned to the expert's own block whatever --retarget-phases said (the
    flag was silently ignored there). Given phases they now go for the block nearest the gripper;
    by default they still return, so the shipped recipe's demos are unchanged. cup_stack refuses
    phases: its next cup is the order's."""
    env = FlowControlPandaEnv("five_block", obs_images=False, gap_cm=4)
    outcomes = {}
    for phases in (None, ("approach", "descend")):
        cfg = ExpertConfig(careful_place=True, push_start_s=(0.0, 2.0), retarget_phases=phases)
        rows = [run_expert_episode(env, s, cfg, noise=0.08, push_prob=1.0) for s in range(8)]
        outcomes[phases] = [r["choice"].get("retargeted_from") for r in rows]
        for r in rows:  # the expert places the block it ends up going for
            assert r["info"]["placed"] == r["choice"]["block"], r
    assert not any(outcomes[None])
    assert sum(x is not None for x in outcomes[("approach", "descend")]) >= 2, outcomes

    cup = FlowControlPandaEnv("cup_stack", obs_images=False)
    cup.reset(seed=0)
    assert ScriptedExpert(cup, ExpertConfig()).retarget_phases == ()
    with pytest.raises(ValueError, match="--retarget-phases"):
        ScriptedExpert(cup, ExpertConfig(retarget_phases=("approach",)))


def test_expert_retargets_to_a_given_object_and_descends_from_below_its_approach():
    """retarget(obj): the plan moves that object instead, from its approach; skip_passed_approach
    goes on to the descent only when the arm is already below the approach point (a policy drove it
    down beside it), and an object of another kind or not in the scene is refused."""
    env = FlowControlPandaEnv("five_block", obs_images=False, gap_cm=4)
    env.reset(seed=5)
    ex = ScriptedExpert(env, ExpertConfig(), seed=5)
    ex.reset()
    own = ex.plan[0].obj
    other = next(n for n in env.objects() if n.startswith("block_") and n != own)
    assert not ex.skip_passed_approach() and ex.phase == "approach"  # at home, above the approach point
    while not (ex.phase == "descend" and env.tcp_pos[2] < ex.plan[0].pos[2] - 0.03):
        env.step(ex.act())
    ex.retarget(other)
    assert ex.plan[0].obj == other and ex.phase == "approach"
    assert ex.choice == {"block": other.removeprefix("block_"), "retargeted_from": own.removeprefix("block_")}
    assert ex.skip_passed_approach() and ex.phase == "descend" and ex.plan[ex.k].obj == other
    assert ex.nearest_candidate() == own  # the arm is still over its first block
    with pytest.raises(ValueError, match="not one of the scene's"):
        ex.retarget("marker_red")


def test_replan_goes_back_for_the_object_in_hand_and_keeps_the_rest_of_the_plan():
    """replan() after the second cup's grasp (cup_stack): that cup's pick starts again from its own
    approach (open gripper), and the first cup's waypoints stay as they were."""
    env = FlowControlPandaEnv("cup_stack", obs_images=False)
    env.reset(seed=3)
    ex = ScriptedExpert(env, ExpertConfig(), seed=3)
    ex.reset()
    first, second = ex.choice["order"][1:]
    for _ in range(3000):
        if ex.phase == "lift" and ex.plan[ex.k].obj == second:
            break
        env.step(ex.act())
    else:
        pytest.fail(f"the expert did not lift {second} in 3000 steps")
    n, done = len(ex.plan), [w for w in ex.plan if w.obj == first]
    approach = next(i for i, w in enumerate(ex.plan) if w.obj == second)
    ex.replan()
    assert ex.phase == "approach" and ex.plan[ex.k].obj == second and ex.k == approach > 0
    assert len(ex.plan) == n and [w for w in ex.plan if w.obj == first] == done
    assert ex.act()[env.action_layout.gripper_dim] == env.embodiment.gripper_range[0]
