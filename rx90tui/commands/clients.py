"""Script clients of the daemon's legacy ports: ``rx90tui ihm`` and ``rx90tui dreams``."""

from __future__ import annotations

import argparse
import asyncio

from rx90tui.commands.common import add_common_args, load, port_arg


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 < value <= 3600.0:
        raise argparse.ArgumentTypeError(f"must be within (0, 3600] s, got {text}")
    return value


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ihm",
        help="a small legacy IHM client: sends each LINE, prints the replies",
        description="Send each LINE to the daemon's legacy IHM port and print the reply to each "
        "1000. Exit status 0 only once the daemon has answered after the last line (it asks 1000 "
        "once more to be sure): 1 if it refused, closed or did not answer within --wait, 2 if "
        "nothing listens there.",
    )
    add_common_args(p)
    p.add_argument("--host", help="daemon host (default: the ihm platform's address)")
    p.add_argument(
        "--port", type=port_arg, help="daemon IHM port (default: the ihm platform's port, 7031)"
    )
    p.add_argument(
        "--wait",
        "--timeout",
        dest="wait",
        type=_positive,
        default=3.0,
        metavar="S",
        help="seconds to wait to connect and for each reply (default 3)",
    )
    p.add_argument(
        "lines",
        nargs="+",
        metavar="LINE",
        help='legacy lines, e.g. "1000" or "10 0 1 3 1 0 0 0 0 0 1 0"',
    )
    p.set_defaults(func=cmd_ihm)

    p = sub.add_parser(
        "dreams",
        help="a stand-in DREAMS display: prints telemetry lines",
        description="Print the daemon's DREAMS telemetry lines. Exit status 0 after --count "
        "lines; 1 if the daemon refused or closed the connection, or sent no line within --wait "
        "(unless --reconnect: then it keeps trying, as a display left running).",
    )
    add_common_args(p)
    p.add_argument("--host", help="daemon host (default: the dreams platform's address)")
    p.add_argument("--port", type=port_arg, help="daemon DREAMS port (default 7032)")
    p.add_argument("--count", type=int, help="stop after this many lines")
    p.add_argument(
        "--wait",
        type=_positive,
        default=5.0,
        metavar="S",
        help="seconds to wait to connect and for each line (default 5)",
    )
    p.add_argument(
        "--reconnect",
        action="store_true",
        help="keep reconnecting when the daemon is away or closes (a display left running)",
    )
    p.set_defaults(func=cmd_dreams)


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
