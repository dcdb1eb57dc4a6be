"""``lerobot-flowcontrol``: the plugin's command line. ``lerobot-flowcontrol --help`` lists the subcommands.

Each subcommand is a module of this package that declares its options next to the code that runs
them: ``HELP``, ``DESCRIPTION``, ``add_arguments(parser)`` and ``run(args)``. Only the subcommand
asked for is imported, and it imports what it needs when it runs, so ``--help`` answers at once
instead of loading LeRobot, torch and MuJoCo first. ``train``, ``record-sim`` and ``policy-server``
hand their arguments to LeRobot's own (draccus) parsers.
"""

from __future__ import annotations

import argparse
import importlib
import sys

PROG = "lerobot-flowcontrol"
DESCRIPTION = (
    "Flow control for LeRobot: steer frozen pi0-family policies through their flow's initial condition."
)

#: name -> the module under lerobot_flowcontrol.cli that holds it, in --help's order.
COMMANDS = {
    "convert": "convert",
    "make-demos": "make_demos",
    "relabel": "relabel",
    "select-successful": "select_successful",
    "recover": "recover",
    "checkpoint": "checkpoint",
    "bench": "bench",
    "average-checkpoints": "average_checkpoints",
    "demo": "demo",
    "play": "play",
}

#: Subcommands whose arguments are LeRobot's own, passed on unparsed.
PASSTHROUGH = {
    "train": "lerobot-train with an in-memory frame reader for state-only datasets (same arguments; "
    "several times faster on small policies)",
    "record-sim": "lerobot-record faster than real time for the simulated robots (lerobot-record's arguments, "
    "plus --end_after_success_s); the same dataset features and labels",
    "policy-server": "lerobot-policy-server with steering, for lerobot-rollout --inference.type=remote and the "
    "flowcontrol_tap robot's --robot.key_source (--policy.path=CHECKPOINT or --config_path=FILE, then "
    "lerobot-policy-server's flags)",
}

#: What a subcommand's failure on bad input looks like: one line on stderr and exit code 1.
_USER_ERRORS = (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError, RuntimeError)


def config_from_args(cls, args: argparse.Namespace, **overrides):
    """The subcommand's dataclass config from its parsed options, which are named as its fields
    (``overrides`` for the few that need a conversion). An option that names no field is a bug
    here, not a setting to drop silently."""
    import dataclasses

    fields = {f.name for f in dataclasses.fields(cls)}
    values = {k: v for k, v in vars(args).items() if k != "command"}
    stray = sorted(set(values) - fields)
    if stray:
        raise TypeError(f"options {stray} are not fields of {cls.__name__}")
    return cls(**{**values, **overrides})


def _command_module(name: str):
    return importlib.import_module(f"{__name__}.{COMMANDS[name]}")


def _top_parser() -> argparse.ArgumentParser:
    """The subcommand list: names and one-line helps (each module's options are not built)."""
    parser = argparse.ArgumentParser(prog=PROG, description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        sub.add_parser(name, help=_command_module(name).HELP, add_help=False)
    for name, text in PASSTHROUGH.items():
        sub.add_parser(name, help=text, add_help=False)
    return parser


def command_parser(name: str) -> argparse.ArgumentParser:
    """The full parser of subcommand ``name``."""
    module = _command_module(name)
    parser = argparse.ArgumentParser(prog=f"{PROG} {name}", description=module.DESCRIPTION or module.HELP)
    module.add_arguments(parser)
    return parser


def _policy_server(args: list[str]) -> int:
    from lerobot_flowcontrol.plugin import register

    register()
    from lerobot_flowcontrol.remote_inference.server import main as serve_main

    serve_main(args)
    return 0


def _passthrough(name: str, args: list[str]) -> int:
    from lerobot_flowcontrol.core.errors import FlowControlError

    if name == "train":
        from lerobot_flowcontrol.data.train import train_main

        train_main(args)
        return 0
    if name == "record-sim":
        from lerobot_flowcontrol.experiments.sim_record import record_sim_main

        try:
            record_sim_main(args)
        except FlowControlError as e:
            print(f"{PROG} {name}: error: {e}", file=sys.stderr)
            return 1
        return 0
    # lerobot-policy-server's flags (draccus): --config_path=FILE, --deployment=..., --model.*
    try:
        return _policy_server(args)
    except (FlowControlError, ValueError, FileNotFoundError) as e:
        print(f"{PROG} {name}: error: {e}", file=sys.stderr)
        return 1


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    name = argv[0] if argv else None
    if name in PASSTHROUGH:
        return _passthrough(name, argv[1:])
    if name not in COMMANDS:
        parser = _top_parser()
        if name is None:
            parser.print_help()
            return 2
        parser.parse_args(argv)  # --help, or an unknown command: argparse's message and exit
        return 2
    args = command_parser(name).parse_args(argv[1:])
    args.command = name
    from lerobot_flowcontrol.core.errors import FlowControlError

    if name != "checkpoint":  # printing a path needs none of LeRobot's registries
        from lerobot_flowcontrol.plugin import register

        register()
    try:
        return _command_module(name).run(args)
    except (FlowControlError, *_USER_ERRORS) as e:
        print(f"{PROG} {name}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
