"""Script clients of the daemon's legacy ports: ``rx90tui ihm`` and ``rx90tui dreams``."""

from __future__ import annotations

import argparse
import asyncio

from rx90tui.commands.common import load, number_arg, port_arg, subcommand


def _client(
    sub: argparse._SubParsersAction, name: str, func, help: str, description: str, wait_s: float
) -> argparse.ArgumentParser:
    """A client of the daemon's ``name`` platform: its address (default: the configuration's)
    and how long to wait."""
    p = subcommand(sub, func, help, description)
    p.add_argument("--host", help=f"daemon host (default: the {name} platform's address)")
    p.add_argument(
        "--port", type=port_arg, help=f"daemon port (default: the {name} platform's port)"
    )
    p.add_argument(
        "--wait",
        type=number_arg(above=0.0, hi=3600.0, unit=" s"),
        default=wait_s,
        metavar="S",
        help=f"seconds to wait to connect and for each reply or line (default {wait_s:g})",
    )
    return p


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = _client(
        sub,
        "ihm",
        cmd_ihm,
        "a small legacy IHM client: sends each LINE, prints the replies",
        "Send each LINE to the daemon's legacy IHM port and print the reply to each "
        "1000. Exit status 0 only once the daemon has answered after the last line (it asks 1000 "
        "once more to be sure): 1 if it refused, closed or did not answer within --wait, 2 if "
        "nothing listens there.",
        3.0,
    )
    p.add_argument("--timeout", dest="wait", type=number_arg(above=0.0, hi=3600.0, unit=" s"),
                   help=argparse.SUPPRESS)  # fmt: skip
    p.add_argument(
        "lines",
        nargs="+",
        metavar="LINE",
        help='legacy lines, e.g. "1000" or "10 0 1 3 1 0 0 0 0 0 1 0"',
    )
    p = _client(
        sub,
        "dreams",
        cmd_dreams,
        "a stand-in DREAMS display: prints telemetry lines",
        "Print the daemon's DREAMS telemetry lines. Exit status 0 after --count "
        "lines; 1 if the daemon refused or closed the connection, or sent no line within --wait "
        "(unless --reconnect: then it keeps trying, as a display left running).",
        5.0,
    )
    p.add_argument("--count", type=int, help="stop after this many lines")
    p.add_argument(
        "--reconnect",
        action="store_true",
        help="keep reconnecting when the daemon is away or closes (a display left running)",
    )


def _address(args: argparse.Namespace, platform: str) -> tuple[str, int]:
    host, port = load(args).platforms[platform]
    return args.host or host, args.port or port


def cmd_ihm(args: argparse.Namespace) -> int:
    from rx90tui.tools.ihm_client import run_ihm

    host, port = _address(args, "ihm")
    try:
        return asyncio.run(run_ihm(host, port, args.lines, args.wait))
    except KeyboardInterrupt:
        return 130


def cmd_dreams(args: argparse.Namespace) -> int:
    from rx90tui.tools.dreams_client import run_dreams

    host, port = _address(args, "dreams")
    try:
        return asyncio.run(
            run_dreams(host, port, args.count, wait_s=args.wait, reconnect=args.reconnect)
        )
    except KeyboardInterrupt:
        return 0
