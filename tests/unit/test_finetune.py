"""Fine-tune pipeline pieces: episode selection (labels, base stats, refusals) and simulated operators."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from lerobot_flowcontrol.embodiment import PANDA
from lerobot_flowcontrol.sim.experts import ExpertConfig, ScriptedExpert
from lerobot_flowcontrol.sim.operators import SimulatedOperator, parse_operator_spec
from lerobot_flowcontrol.sim.robots.panda import FlowControlPandaEnv
from lerobot_flowcontrol.teleop.keys import make_key_source

BIN = Path(sys.executable).parent

ENV = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl")


def _drive(task, side_prob, operator, steps=45, seed=3):
    env = FlowControlPandaEnv(task, obs_images=False)
    env.reset(seed=seed)
    ex = ScriptedExpert(env, ExpertConfig(left_prob=side_prob, wrong_marker_prob=side_prob), seed=seed)
    ex.reset()
    pressed = []
    for t in range(steps):
        pressed.append(operator(env, t).held)
        env.step(ex.act())
    return pressed


def test_operator_steers_only_when_the_policy_heads_the_wrong_way():
    op = SimulatedOperator("average", target="left")
    wrong = _drive("two_block", 0.0, op)  # the arm heads right; the operator wants left
    assert any("left" in k for k in wrong)
    first = next(i for i, k in enumerate(wrong) if k)
    assert first >= round(op.skill.reaction_s * 15)  # not before it could have seen anything
    right = _drive("two_block", 1.0, SimulatedOperator("average", target="left"))
    assert not any(k - {"mark_success"} for k in right)
    # marker_bowl: red is the goal; a wrong marker makes it steer, the red one does not
    assert any(k for k in _drive("marker_bowl", 1.0, SimulatedOperator("average")))
    assert not any(k - {"mark_success"} for k in _drive("marker_bowl", 0.0, SimulatedOperator("average")))


def test_operator_key_source_reads_the_sim_robot():
    from lerobot_flowcontrol.robots import FlowControlPandaSimConfig
    from lerobot_flowcontrol.robots.flowcontrol_panda_sim import FlowControlPandaSim

    assert parse_operator_spec("operator:novice,target=left,seed=3") == (
        "novice",
        {"target": "left", "seed": 3},
    )
    with pytest.raises(ValueError, match="skill"):
        parse_operator_spec("operator:wizard")
    robot = FlowControlPandaSim(FlowControlPandaSimConfig(task="two_block", camera_names=[], seed=3))
    robot.connect()
    src = make_key_source("operator:expert,target=left", fps=PANDA.control_hz)
    src.start()
    ex = ScriptedExpert(robot.env, ExpertConfig(left_prob=0.0), seed=3)
    ex.reset()
    seen = set()
    for _ in range(40):
        robot.get_observation()
        seen |= src.poll().held
        a = ex.act()
        robot.send_action({n: float(v) for n, v in zip(robot.action_features, a, strict=True)})
    robot.disconnect()
    assert "left" in seen
