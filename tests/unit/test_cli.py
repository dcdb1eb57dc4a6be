"""The command line: each subcommand's options are the fields of the config its code takes."""

from __future__ import annotations

import argparse

import pytest

from lerobot_flowcontrol.cli import command_parser, config_from_args


def test_options_become_the_config_and_a_stray_one_is_a_bug():
    from lerobot_flowcontrol.data.demos import DemoConfig
    from lerobot_flowcontrol.experiments.play import PlayConfig
    from lerobot_flowcontrol.experiments.relabel import RelabelConfig

    args = command_parser("make-demos").parse_args(
        ["--task", "two_block", "--episodes", "3", "--out", "d", "--careful-place", "--left-prob", "0.4"]
    )
    demos = config_from_args(DemoConfig, args)
    assert (demos.episodes, demos.careful_place, demos.left_prob, demos.out) == (3, True, 0.4, "d")
    args = command_parser("relabel").parse_args(
        ["--policy", "p", "--task", "two_block", "--episodes", "2", "--out", "o"]
    )
    assert config_from_args(RelabelConfig, args).policy == "p"
    args = command_parser("play").parse_args(["--port", "0"])
    assert config_from_args(PlayConfig, args, threads=None).threads is None
    with pytest.raises(TypeError, match=r"\['bogus'\] are not fields of RelabelConfig"):
        config_from_args(RelabelConfig, argparse.Namespace(bogus=1))
