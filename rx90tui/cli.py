"""Command line: ``rx90tui [--demo]`` (the console) and its subcommands.

Every command takes ``--config FILE`` (TOML; see ``config/rx90tui.toml``) and ``--help``.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys

from rx90tui import __version__
from rx90tui.errors import ConfigError

log = logging.getLogger("rx90tui")

SITE_CHOICES = {"opto": 0, "fob": 1, "souris": 2}


def _add_config(p: argparse.ArgumentParser, top: bool = False) -> None:
    # SUPPRESS on a subcommand's copy: it must not overwrite what came before the subcommand
    p.add_argument(
        "--config",
        metavar="FILE",
        default=None if top else argparse.SUPPRESS,
        help="TOML configuration file (default: built-in loopback defaults)",
    )
    p.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        default=False if top else argparse.SUPPRESS,
        help="log debug messages",
    )


def build_parser() -> argparse.ArgumentParser:
    from rx90tui.arm import kin_cli
    from rx90tui.record import cli as record_cli

    parser = argparse.ArgumentParser(
        prog="rx90tui",
        description="Operator console and daemon for the Stäubli RX90 teleoperation cell. "
        "Without a command: the Textual console, hosting the daemon.",
    )
    parser.add_argument("--version", action="version", version=f"rx90tui {__version__}")
    _add_config(parser, top=True)
    parser.add_argument(
        "--demo", action="store_true", help="also start a simulated master site in-process"
    )
    parser.add_argument("--record", metavar="FILE", help="record the session to FILE (JSON Lines)")
    parser.set_defaults(func=cmd_console)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("daemon", help="headless daemon (teleoperation without the console)")
    _add_config(p)
    p.add_argument(
        "--demo", action="store_true", help="also start a simulated master site in-process"
    )
    p.add_argument("--record", metavar="FILE", help="record the session to FILE (JSON Lines)")
    p.set_defaults(func=cmd_daemon)

    p = sub.add_parser("site-sim", help="a stand-alone simulated master site (P1 server)")
    _add_config(p)
    p.add_argument("site", choices=sorted(SITE_CHOICES), help="which tracker it stands for")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, required=True, help="port to listen on")
    p.add_argument(
        "--rate",
        type=float,
        default=100.0,
        metavar="HZ",
        help="pose lines per second (default 100)",
    )
    p.set_defaults(func=cmd_site_sim)

    p = sub.add_parser("ihm", help="a small legacy IHM client: sends each LINE, prints any reply")
    _add_config(p)
    p.add_argument("--host", help="daemon host (default: the ihm platform's address)")
    p.add_argument(
        "--port", type=int, help="daemon IHM port (default: the ihm platform's port, 7031)"
    )
    p.add_argument(
        "--timeout", type=float, default=3.0, help="seconds to wait for a reply (default 3)"
    )
    p.add_argument(
        "lines",
        nargs="+",
        metavar="LINE",
        help='legacy lines, e.g. "1000" or "10 0 1 3 1 0 0 0 0 0 1 0"',
    )
    p.set_defaults(func=cmd_ihm)

    p = sub.add_parser("dreams", help="a stand-in DREAMS display: prints telemetry lines")
    _add_config(p)
    p.add_argument("--host", help="daemon host (default: the dreams platform's address)")
    p.add_argument("--port", type=int, help="daemon DREAMS port (default 7032)")
    p.add_argument("--count", type=int, help="stop after this many lines")
    p.set_defaults(func=cmd_dreams)

    kin_cli.add_parser(sub).set_defaults(func=kin_cli.run)
    record_cli.add_parsers(sub)
    return parser


def setup_logging(verbose: bool, stream=None) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
        stream=stream or sys.stderr,
    )


def load(args: argparse.Namespace):
    from rx90tui.config import load_config

    return load_config(getattr(args, "config", None))


# -- commands --------------------------------------------------------------------------------
def cmd_console(args: argparse.Namespace) -> int:
    from rx90tui.console.app import run_console

    return run_console(
        load(args), demo=args.demo, record=args.record, verbose=getattr(args, "verbose", False)
    )


async def run_daemon(config, *, demo: bool, record: str | None) -> int:
    """Run the headless daemon until SIGINT/SIGTERM; the arm holds and everything closes."""
    from rx90tui.daemon import Daemon
    from rx90tui.demo import demo_config, make_site_simulator

    if demo:
        config = demo_config(config)
    daemon = Daemon(config, quiet_gc=True)
    sim = make_site_simulator(config) if demo else None
    recorder = None
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        if record:
            from rx90tui.record.recorder import Recorder

            recorder = Recorder(daemon.recording_source(), record)
            recorder.start()
        if sim is not None:
            await sim.start()
        await daemon.start()
        ihm, dreams = daemon.ihm_listener, daemon.dreams_listener
        log.info(
            "daemon running: IHM on %s:%s, DREAMS on %s:%s",
            ihm.address[0],
            ihm.port,
            dreams.address[0],
            dreams.port,
        )
        if demo:
            log.info(
                'demo: simulated %s site on %s:%s; select it with: rx90tui ihm "10 0 1 0 1 0 0 0 0 0 1 0"',
                config.demo.site,
                sim.host,
                sim.bound_port,
            )
        await stop.wait()
        log.info("stopping (signal)")
    except OSError as exc:
        log.error("cannot start: %s", exc)
        return 1
    finally:
        await daemon.stop()
        if sim is not None:
            await sim.stop()
        if recorder is not None:
            recorder.stop()
    return 0


def cmd_daemon(args: argparse.Namespace) -> int:
    setup_logging(getattr(args, "verbose", False))
    return asyncio.run(run_daemon(load(args), demo=args.demo, record=args.record))


def cmd_site_sim(args: argparse.Namespace) -> int:
    from rx90tui.sim.site_sim import serve_forever

    setup_logging(getattr(args, "verbose", False))
    if not 0 < args.rate <= 5000:
        print("rx90tui site-sim: --rate must be within (0, 5000] Hz", file=sys.stderr)
        return 2
    try:
        asyncio.run(serve_forever(args.host, args.port, args.rate))
    except KeyboardInterrupt:
        pass
    except OSError as exc:
        print(f"rx90tui site-sim: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr)
        return 1
    return 0


def _address(args: argparse.Namespace, platform: str) -> tuple[str, int]:
    host, port = load(args).platforms[platform]
    return args.host or host, args.port or port


def cmd_ihm(args: argparse.Namespace) -> int:
    from rx90tui.tools.ihm_client import run_ihm

    host, port = _address(args, "ihm")
    return asyncio.run(run_ihm(host, port, args.lines, args.timeout))


def cmd_dreams(args: argparse.Namespace) -> int:
    from rx90tui.tools.dreams_client import run_dreams

    host, port = _address(args, "dreams")
    try:
        return asyncio.run(run_dreams(host, port, args.count))
    except KeyboardInterrupt:
        return 0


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


if __name__ == "__main__":
    sys.exit(main())
