"""The command line: ``rx90tui [--demo]`` (the console) and its subcommands, one module a group.

- :mod:`~rx90tui.commands.cell`: the console and ``daemon`` (the cell itself);
- :mod:`~rx90tui.commands.clients`: ``ihm`` and ``dreams``, script clients of the legacy ports;
- :mod:`~rx90tui.commands.stand_ins`: ``site-sim``, a simulated master site;
- :mod:`~rx90tui.commands.kin`: ``kin fk|ik``;
- :mod:`~rx90tui.commands.session`: ``replay`` and ``session info|export|plot``;
- :mod:`~rx90tui.commands.optotrak`: ``optotrak``, the Optotrak master-site driver;
- :mod:`~rx90tui.commands.calibrate`: ``calibrate``, a tracker registered to the robot;
- :mod:`~rx90tui.commands.trackers`: ``fob``, ``spacemouse`` (master-site drivers), ``fob-sim``, ``spnav-sim``;
- :mod:`~rx90tui.commands.attach`: ``attach``, the console on a running daemon's socket;
- :mod:`~rx90tui.commands.robot`: ``vplus-sim`` and ``stream-sim``, the arm controllers' stand-ins;
- :mod:`~rx90tui.commands.ros2`: ``ros2-sim``, a ROS 2 user on DDS;
- :mod:`~rx90tui.commands.common`: ``--config``/``-v``/``--log`` and logging set-up.

Every command takes ``--config FILE`` (TOML; see ``config/rx90tui.toml``) and ``--help``.
This is the top floor: nothing in the library imports it.
"""

from __future__ import annotations

import argparse
import sys

from rx90tui import __version__
from rx90tui.commands import (
    attach,
    calibrate,
    cell,
    clients,
    kin,
    optotrak,
    robot,
    ros2,
    session,
    stand_ins,
    trackers,
)
from rx90tui.commands.common import add_common_args
from rx90tui.errors import ConfigError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rx90tui",
        description="Operator console and daemon for the Stäubli RX90 teleoperation cell. "
        "Without a command: the Textual console, hosting the daemon.",
    )
    parser.add_argument("--version", action="version", version=f"rx90tui {__version__}")
    add_common_args(parser, top=True, log_file=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    cell.add_parsers(parser, sub)
    stand_ins.add_parsers(sub)
    clients.add_parsers(sub)
    kin.add_parser(sub).set_defaults(func=kin.run)
    session.add_parsers(sub)
    optotrak.add_parsers(sub)
    calibrate.add_parsers(sub)
    trackers.add_parsers(sub)
    attach.add_parsers(sub)
    robot.add_parsers(sub)
    ros2.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"rx90tui: configuration error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


__all__ = ["build_parser", "main"]
