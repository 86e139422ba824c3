"""``rx90tui attach [--socket PATH] [--read-only]``: the console over a running daemon; and
``rx90tui serve [--port 8000]``: that console, read-only, in a browser.

The same console, panels and keys as ``rx90tui``, on the local control socket of a daemon
that already runs (headless ``rx90tui daemon``, or a console hosting it) — see docs/operator.md, "The
console", "Attaching to a running daemon". Quitting, or losing the terminal, leaves the daemon
running. ``serve`` publishes ``rx90tui attach --read-only`` with textual-serve (the optional
extra ``web``: ``pip install 'rx90tui[web]'``), on loopback unless ``--host`` says otherwise:
each browser tab runs its own read-only console, which refuses every action.
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import shlex
import sys

from rx90tui.commands.common import add_common_args, load, port_arg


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
    p.add_argument(
        "--nice",
        type=int,
        default=ATTACH_NICE,
        metavar="N",
        help=f"lower this console's CPU priority by N (default {ATTACH_NICE}; 0 keeps it): "
        "the daemon's control cycle keeps the CPUs first",
    )
    p.set_defaults(func=cmd_attach)

    s = sub.add_parser(
        "serve",
        help="a read-only console in a browser (textual-serve: pip install 'rx90tui[web]')",
        description="Publish 'rx90tui attach --read-only' in a web browser with textual-serve "
        "(the optional extra 'web'). Each browser tab is a read-only console of the running "
        "daemon: it shows everything and refuses every action. Loopback only by default; "
        "reach it from elsewhere through an SSH tunnel (ssh -L 8000:127.0.0.1:8000 HOST).",
    )
    add_common_args(s)
    s.add_argument("--port", type=port_arg, default=8000, help="HTTP port (default 8000)")
    s.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1, loopback: nothing outside this "
        "machine can connect)",
    )
    s.add_argument(
        "--socket", metavar="PATH", default=None, help="the daemon's control socket (as attach)"
    )
    s.set_defaults(func=cmd_serve)


#: How much an attached console lowers its CPU priority (``nice``). On the lab's two-core
#: machine two attached consoles redrawing at normal priority took the daemon's control-cycle
#: lateness p99 from 1.4 to 5.9 ms, at nice 19 to 2.0 ms; the daemon's own work for them (its
#: CPU use) was the same (docs/benchmarks.md, ``bench/console_latency.py``): what slowed it was
#: their competing for the CPUs. A console's 10 Hz redraw needs no more than what is left.
ATTACH_NICE = 10


def lower_priority(nice: int) -> None:
    """Lower this process's CPU priority by ``nice`` (0: unchanged). Best effort: where the
    system refuses, the console still runs (it says so in the log)."""
    if nice <= 0:
        return
    try:
        os.nice(nice)
    except OSError as exc:
        logging.getLogger("rx90tui.console").warning("could not lower the priority: %s", exc)


def cmd_attach(args: argparse.Namespace) -> int:
    from rx90tui.console.app import run_attached

    lower_priority(args.nice)
    config = load(args)
    path = args.socket or str(config.control.socket_path())
    return run_attached(
        config, path, read_only=args.read_only, verbose=getattr(args, "verbose", False)
    )


#: What ``rx90tui serve`` says when textual-serve is not installed.
WEB_EXTRA_MISSING = (
    "rx90tui serve needs textual-serve, the optional extra 'web': "
    "pip install 'rx90tui[web]' (or pip install textual-serve)"
)


def cmd_serve(args: argparse.Namespace) -> int:
    """Serve a read-only attached console over HTTP until interrupted (Ctrl-C)."""
    try:
        from textual_serve.server import Server
    except ImportError as exc:
        print(f"rx90tui serve: {WEB_EXTRA_MISSING} ({exc})", file=sys.stderr)
        return 2
    if not 0 < args.port < 65536:
        print(f"rx90tui serve: --port must be 1-65535, got {args.port}", file=sys.stderr)
        return 2
    config = load(args)
    path = args.socket or str(config.control.socket_path())
    # each browser tab's console: read-only, at the attached consoles' lower priority
    command = [sys.executable, "-m", "rx90tui", "attach", "--read-only", "--socket", path]
    if getattr(args, "config", None):
        command[3:3] = ["--config", args.config]
    try:
        loopback = ipaddress.ip_address(args.host).is_loopback
    except ValueError:
        loopback = args.host == "localhost"
    if not loopback:
        print(
            f"rx90tui serve: WARNING listening on {args.host}, not loopback: anyone who can "
            "reach this port sees the cell (read-only)",
            file=sys.stderr,
        )
    print(
        f"rx90tui serve: http://{args.host}:{args.port}/ shows a read-only console of the "
        f"daemon at {path}",
        file=sys.stderr,
        flush=True,
    )
    Server(shlex.join(command), host=args.host, port=args.port, title="rx90tui (read-only)").serve()
    return 0
