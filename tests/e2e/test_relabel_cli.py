"""``lerobot-flowcontrol relabel``: a policy's states up to its grasp, labelled by the scripted expert."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BIN = Path(sys.executable).parent


def _relabel(cli_env, cwd: Path, out: Path, *flags: str) -> subprocess.CompletedProcess:
    """``lerobot-flowcontrol relabel`` of the shipped five_block at 4 cm, steered by the `average`
    operator, 4 actions per chunk, into ``out``."""
    from lerobot_flowcontrol.checkpoints import checkpoint_path

    cmd = [
        str(BIN / "lerobot-flowcontrol"),
        "relabel",
        f"--policy={checkpoint_path('five_block')}",
        "--task=five_block",
        "--gap-cm=4",
        "--operator=average",
        "--careful-place",
        "--n-action-steps=4",
        f"--out={out}",
        *flags,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, env=cli_env(), cwd=cwd)


def _records(out: Path) -> list[dict]:
    return [
        json.loads(line) for line in (out / "meta" / "flowcontrol_episodes.jsonl").read_text().splitlines()
    ]


def test_relabel_writes_the_policys_states_with_the_experts_actions(cli_env, tmp_path):
    """Two steered five_block episodes of the shipped policy: a dataset with make-demos' features;
    each episode's frames end at or before the policy's first close; the first frame is the reset
    state, labelled with the action the expert planned for the recorded object gives there; an
    existing output is refused."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_flowcontrol.data.demos import demo_features
    from lerobot_flowcontrol.sim.experts import ExpertConfig, ScriptedExpert
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    out = tmp_path / "relabelled"
    r = _relabel(cli_env, tmp_path, out, "--episodes=2")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "relabelled 2 of 2 episodes" in r.stdout
    records = _records(out)
    assert [rec["seed"] for rec in records] == [900000, 900001] and all(rec["kept"] for rec in records)
    assert json.loads((out / "meta" / "flowcontrol_relabel_config.json").read_text())["n_action_steps"] == 4
    ds = LeRobotDataset("local/flowcontrol_five_block_relabel", root=out)
    env = FlowControlPandaEnv("five_block", obs_images=False, gap_cm=4)
    want = demo_features(env, "none")
    assert {k: tuple(v["shape"]) for k, v in want.items()} == {
        k: tuple(ds.features[k]["shape"]) for k in want
    }
    assert ds.meta.total_episodes == 2 and len(ds) == sum(rec["frames"] for rec in records)
    ep = np.asarray(ds.hf_dataset["episode_index"])
    names = [o.name for o in env.layout.objects]
    for i, rec in enumerate(records):
        rows = np.flatnonzero(ep == i)
        # The policy's own run, ended by its close before the episode's time is up.
        assert 0 < len(rows) == rec["frames"] < env.task.max_seconds * env.control_hz
        first = ds.hf_dataset[int(rows[0])]
        assert int(np.asarray(first["expert.choice"]).reshape(-1)[0]) == names.index(rec["target"])
        obs, _ = env.reset(seed=rec["seed"])
        np.testing.assert_array_equal(np.asarray(first["observation.state"]), obs["agent_pos"])
        expert = ScriptedExpert(env, ExpertConfig(careful_place=True), seed=rec["seed"] + 7919)
        expert.reset()
        expert.retarget(rec["target"])
        expert.skip_passed_approach()
        np.testing.assert_allclose(np.asarray(first["action"]), expert.act(), atol=1e-6)
    r = _relabel(cli_env, tmp_path, out, "--episodes=2")
    assert r.returncode != 0 and "already exists" in r.stderr


def test_relabel_labels_through_a_missed_grasp(cli_env, tmp_path):
    """Seed 900000 at 4 cm, steered: the shipped five_block policy's first close lifts nothing.
    Without --label-misses the frames end at that close; with it they go on,
    as an episode of their own, relabelled by the expert re-planned after the miss."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_flowcontrol.checkpoints import checkpoint_path
    from lerobot_flowcontrol.experiments.relabel import RelabelConfig, miss_window_steps
    from lerobot_flowcontrol.experiments.rollouts import load_policy, run_episode
    from lerobot_flowcontrol.sim.operators import LIFTED_Z, SimulatedOperator
    from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv

    def relabelled(out, *extra):
        r = _relabel(cli_env, tmp_path, out, "--episodes=1", "--seed=900000", *extra)
        assert r.returncode == 0, r.stderr[-3000:]
        (rec,) = _records(out)
        return r.stdout, rec, LeRobotDataset("local/flowcontrol_five_block_relabel", root=out)

    _, plain, plain_ds = relabelled(tmp_path / "plain")
    stdout, rec, ds = relabelled(tmp_path / "misses", "--label-misses")
    assert "1 missed the first grasp and were labelled through it" in stdout
    assert plain["missed"] is None and rec["missed"] is True and rec["closed_at"] == plain["closed_at"]
    assert plain_ds.meta.total_episodes == 1 and len(plain_ds) == plain["frames"] == plain["closed_at"] + 1
    # The grasp as without the flag, and the miss as an episode of its own.
    assert (rec["episode_index"], rec["miss_episode_index"]) == (0, 1) and ds.meta.total_episodes == 2
    ep = np.asarray(ds.hf_dataset["episode_index"])
    grasp, miss = np.flatnonzero(ep == 0), np.flatnonzero(ep == 1)
    assert len(grasp) == len(plain_ds) and len(miss) == rec["miss_frames"] > 0
    assert len(ds) == rec["frames"] == len(grasp) + len(miss)
    np.testing.assert_array_equal(
        np.asarray(ds.hf_dataset["action"][: len(grasp)]), np.asarray(plain_ds.hf_dataset["action"])
    )
    env = FlowControlPandaEnv("five_block", obs_images=False, gap_cm=4)
    g = env.action_layout.gripper_dim
    open_ = env.embodiment.gripper_range[0]
    names = [o.name for o in env.layout.objects]
    # The miss starts at the window's end (MISS_WINDOW_S after the close): its first state is the
    # policy's own at that step (the same episode run here), the block still down, and the expert
    # re-planned there goes back for it with the gripper open, whatever the policy did with its own.
    assert rec["miss_from"] == rec["closed_at"] + miss_window_steps(env.control_hz)
    policy, pre, post = load_policy(str(checkpoint_path("five_block")))
    run = []
    run_episode(
        policy,
        pre,
        post,
        env,
        900000,
        operator=SimulatedOperator("average", seed=RelabelConfig.operator_seed),  # relabel's default
        on_step=lambda obs, action: run.append(np.array(obs["agent_pos"], copy=True)),
    )
    env.close()
    states = np.asarray(ds.hf_dataset["observation.state"])
    np.testing.assert_array_equal(states[grasp], np.stack(run[: len(grasp)]))
    np.testing.assert_array_equal(states[miss[0]], run[rec["miss_from"]])
    first = int(miss[0])
    z = env.layout.position_slices()[names.index(rec["target"])][0] + 2  # the target's height
    assert np.asarray(ds.hf_dataset["observation.environment_state"][first])[z] < LIFTED_Z
    assert np.asarray(ds.hf_dataset["action"][first])[g] == open_


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--task=five_block", "--episodes=0"], "--episodes must be positive"),
        (["--task=cup_stack", "--episodes=1"], "invalid choice"),
        (["--task=five_block", "--episodes=1", "--n-action-steps=0"], "--n-action-steps must be positive"),
    ],
)
def test_relabel_refuses_bad_input(cli_env, tmp_path, flags, message):
    r = subprocess.run(
        [str(BIN / "lerobot-flowcontrol"), "relabel", "--policy=x", f"--out={tmp_path / 'o'}", *flags],
        capture_output=True,
        text=True,
        env=cli_env(),
        cwd=tmp_path,
    )
    assert r.returncode != 0 and message in r.stderr
