"""``rx90tui attach [--socket PATH] [--read-only]``: the console over a running daemon.

The same console, panels and keys as ``rx90tui``, on the local control socket of a daemon
that already runs (headless ``rx90tui daemon``, or a console hosting it) — see README "The
console", "Attaching to a running daemon". Quitting, or losing the terminal, leaves the daemon
running.
"""

from __future__ import annotations

import argparse

from rx90tui.commands.common import add_common_args, load


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "attach",
        help="the console on a running daemon's control socket (the daemon keeps running)",
        description="The console, attached to a running daemon through its local control "
        "socket. Quitting it leaves the daemon running.",
    )
    add_common_args(p)
    p.add_argument(
        "--socket",
        metavar="PATH",
        default=None,
        help="the daemon's control socket (default: [control] socket, else "
        "$XDG_RUNTIME_DIR/rx90tui/control.sock)",
    )
    p.add_argument(
        "--read-only",
        action="store_true",
        help="an observer: shows everything, refuses every action (STOP included)",
    )
    p.set_defaults(func=cmd_attach)


def cmd_attach(args: argparse.Namespace) -> int:
    from rx90tui.console.app import run_attached

    config = load(args)
    path = args.socket or str(config.control.socket_path())
    return run_attached(
        config, path, read_only=args.read_only, verbose=getattr(args, "verbose", False)
    )
