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
import sys

from rx90tui.commands.common import listen_args, load, number_arg, setup_logging, subcommand


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, cmd_attach)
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
        default=None,
        metavar="N",
        help=f"lower this console's CPU priority by N (default {ATTACH_NICE}, with --read-only "
        f"{OBSERVER_NICE}; 0 keeps it): the daemon's control cycle keeps the CPUs first",
    )
    p.add_argument(
        "--name",
        default=None,
        help="how the daemon's log names this console (default USER@HOST)",
    )
    # rx90tui's own console process: a socket to its parent's daemon (run_console)
    p.add_argument("--hosted-fd", type=int, default=None, help=argparse.SUPPRESS)

    s = subcommand(
        sub,
        cmd_serve,
        help="a read-only console in a browser (textual-serve: pip install 'rx90tui[web]')",
        description="Publish 'rx90tui attach --read-only' in a web browser with textual-serve "
        "(the optional extra 'web'). Each browser tab is a read-only console of the running "
        "daemon: it shows everything and refuses every action. Loopback only by default; "
        "reach it from elsewhere through an SSH tunnel (ssh -L 8000:127.0.0.1:8000 HOST).",
    )
    listen_args(s, "HTTP port (default 8000)", port=8000)
    s.add_argument(
        "--socket", metavar="PATH", default=None, help="the daemon's control socket (as attach)"
    )
    s.add_argument(
        "--max-viewers",
        type=_viewers_arg,
        default=MAX_VIEWERS,
        metavar="N",
        help=f"browser tabs at once (default {MAX_VIEWERS}); one more gets 503. The daemon "
        "also bounds its read-only consoles ([control] max_observers)",
    )


#: The default of ``serve --max-viewers`` (:data:`rx90tui.console.web.MAX_VIEWERS`, which is
#: not imported here: ``rx90tui --help`` must not need textual-serve).
MAX_VIEWERS = 4


#: ``serve --max-viewers``: browser tabs at once.
_viewers_arg = number_arg(int, lo=1, hi=64, unit=" viewers")


#: How much an attached console lowers its CPU priority (``nice``). On the lab's two-core
#: machine two attached consoles redrawing at normal priority took the daemon's control-cycle
#: lateness p99 from 1.4 to 5.9 ms, at nice 19 to 2.0 ms; the daemon's own work for them (its
#: CPU use) was the same (docs/benchmarks.md, ``bench/console_latency.py``): what slowed it was
#: their competing for the CPUs. A console's 10 Hz redraw needs no more than what is left.
ATTACH_NICE = 10
#: An observer's (``attach --read-only``, each ``serve`` viewer): the lowest priority there is.
#: Sixteen browser tabs at nice 0 took load 10 on the two-core machine and the daemon latched
#: watchdog holds (issue 18); a view that only watches must never compete with the arm.
OBSERVER_NICE = 19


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
    """The console on a running daemon's control socket (the daemon keeps running).

    The console, attached to a running daemon through its local control socket. Quitting
    it leaves the daemon running."""
    from rx90tui.console.app import run_attached

    nice = args.nice if args.nice is not None else OBSERVER_NICE if args.read_only else ATTACH_NICE
    if args.read_only:
        lower_priority(nice)  # an observer never competes with the arm, even to start
    config = load(args)
    path = args.socket or str(config.control.socket_path())
    return run_attached(
        config,
        path,
        read_only=args.read_only,
        verbose=getattr(args, "verbose", False),
        name=args.name,
        hosted_fd=args.hosted_fd,
        # an operator's console, once drawn: its start (the first layout) at the caller's
        # priority, so that a busy machine does not make it take ten seconds to appear
        drawn=None if args.read_only else lambda: lower_priority(nice),
    )


#: What ``rx90tui serve`` says when textual-serve is not installed.
WEB_EXTRA_MISSING = (
    "rx90tui serve needs textual-serve, the optional extra 'web': "
    "pip install 'rx90tui[web]' (or pip install textual-serve)"
)


def cmd_serve(args: argparse.Namespace) -> int:
    """Serve read-only attached consoles over HTTP until interrupted (Ctrl-C), behind a
    token URL (:mod:`rx90tui.console.web`)."""
    try:
        from rx90tui.console.web import ViewerServer
    except ImportError as exc:
        print(f"rx90tui serve: {WEB_EXTRA_MISSING} ({exc})", file=sys.stderr)
        return 2
    if args.port == 0:
        print("rx90tui serve: --port must be 1-65535 (the URL names it), got 0", file=sys.stderr)
        return 2
    config = load(args)
    setup_logging(getattr(args, "verbose", False))
    path = args.socket or str(config.control.socket_path())
    # each browser tab's console: read-only, at the observers' priority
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
            "reach this port and has the URL sees the cell (read-only)",
            file=sys.stderr,
        )
    server = ViewerServer(command, host=args.host, port=args.port, max_viewers=args.max_viewers)
    print(
        f"rx90tui serve: {server.url} shows a read-only console of the daemon at {path} "
        "(the URL holds this serve's secret token: share it only with who may watch)",
        file=sys.stderr,
        flush=True,
    )
    server.serve()
    return 0
