"""The cell itself: ``rx90tui [--demo]`` (the console hosting the daemon) and ``rx90tui daemon``."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import os
import shlex
import signal

from rx90tui.commands.common import (
    load,
    log_to_file_only,
    port_arg,
    setup_logging_for,
    subcommand,
)
from rx90tui.config import Config, parse_config
from rx90tui.core.platforms import PLATFORM_KEYS, validate_port
from rx90tui.errors import ConfigError

log = logging.getLogger("rx90tui")


def add_session_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--demo", action="store_true", help="also start a simulated master site in-process"
    )
    p.add_argument("--record", metavar="FILE", help="record the session to FILE (JSON Lines)")
    p.add_argument(
        "--robot",
        choices=("sim", "vplus", "stream"),
        help="robot backend (overrides [robot] backend)",
    )
    p.add_argument("--device", metavar="PATH", help="V+ terminal serial port ([robot] device)")
    p.add_argument("--baud", type=int, metavar="N", help="V+ terminal baud rate ([robot] baud)")
    p.add_argument(
        "--foxglove",
        nargs="?",
        type=int,
        const=-1,
        metavar="PORT",
        help="serve the live cell to Foxglove (WebSocket on [foxglove] host, 127.0.0.1 by default; "
        "PORT default [foxglove] port, 8765; 0 any free port); needs pip install 'rx90tui[foxglove]'",
    )
    p.add_argument(
        "--ros2",
        action="store_true",
        help="publish the cell on ROS 2 over DDS ([ros2]; loopback only unless allow_remote); "
        "needs pip install 'rx90tui[ros2]'",
    )
    p.add_argument(
        "--host", dest="robot_host", metavar="H", help="--robot stream: controller ([robot] host)"
    )
    p.add_argument(
        "--port", dest="robot_port", type=port_arg, metavar="P", help="--robot stream: [robot] port"
    )


def load_with_robot(args: argparse.Namespace) -> Config:
    """The configuration, with ``--robot/--device/--baud/--host/--port`` over ``[robot]``."""
    config = load(args)
    table = dict(config.raw.get("robot", {}))
    given: dict[str, str] = {}  # the key each option set -> the option, for its errors
    for arg, key, option in _ROBOT_OPTIONS:
        value = getattr(args, arg, None)
        if value is not None:
            table[key] = value
            given[f"robot.{key}"] = option
    if table == config.raw.get("robot", {}):
        return config
    try:
        return parse_config({**config.raw, "robot": table}, config.source)
    except ConfigError as exc:
        option = given.get(exc.key)
        if option is None:
            raise
        # the operator typed it: name the option, not the file that does not say it
        raise ConfigError(f"{option} ({exc.key})", exc.problem) from None


#: (argparse destination, [robot] key, option) of the options over ``[robot]``
_ROBOT_OPTIONS = (
    ("robot", "backend", "--robot"),
    ("device", "device", "--device"),
    ("baud", "baud", "--baud"),
    ("robot_host", "host", "--host"),
    ("robot_port", "port", "--port"),
)


def with_foxglove(config: Config, args: argparse.Namespace) -> Config:
    """``config`` with the live Foxglove view on when ``--foxglove [PORT]`` was given."""
    port = getattr(args, "foxglove", None)
    if port is None:
        return config
    live = dataclasses.replace(config.foxglove, enabled=True)
    if port >= 0:
        try:
            live = dataclasses.replace(live, port=validate_port(port, "port", any_port=True))
        except ValueError as exc:
            raise ConfigError("--foxglove", str(exc)) from None
    return dataclasses.replace(config, foxglove=live)


def with_ros2(config: Config, args: argparse.Namespace) -> Config:
    """``config`` with the ROS 2 node on when ``--ros2`` was given."""
    if not getattr(args, "ros2", False):
        return config
    return dataclasses.replace(config, ros2=dataclasses.replace(config.ros2, enabled=True))


def add_parsers(parser: argparse.ArgumentParser, sub: argparse._SubParsersAction) -> None:
    """The console on the top-level parser, ``daemon`` as a subcommand."""
    add_session_args(parser)
    parser.add_argument(
        "--same-process",
        action="store_true",
        help="draw the console in the process that hosts the daemon (default: a child "
        "process of its own, which keeps the console's work off the daemon's timing)",
    )
    parser.set_defaults(func=cmd_console)
    p = subcommand(
        sub,
        cmd_daemon,
        "headless daemon (teleoperation without the console)",
        log_file=True,
    )
    add_session_args(p)


def cmd_console(args: argparse.Namespace) -> int:
    from rx90tui.commands.attach import ATTACH_NICE
    from rx90tui.console.app import run_console

    config = with_ros2(with_foxglove(load_with_robot(args), args), args)
    log_to_file_only(args, config)
    return run_console(
        config,
        demo=args.demo,
        record=_from_cwd(args.record),
        verbose=getattr(args, "verbose", False),
        same_process=args.same_process,
        console_nice=ATTACH_NICE,
    )


async def run_daemon(config: Config, *, demo: bool, record: str | None) -> int:
    """Run the headless daemon until SIGINT/SIGTERM or a fatal error, then stop in the
    session's stop order (:mod:`rx90tui.runtime`): the arm brakes to rest, everything closes.
    SIGHUP reloads the scene from the ``--config`` file (:meth:`Daemon.reload_scene`).

    Returns the exit status: 0 after a signal, 1 if it could not start or failed.
    """
    from rx90tui.runtime import Session

    # headless: the demo site is started, not selected (the log says how to select it)
    session = Session(config, demo=demo, record=record, quiet_gc=True, select_demo_site=False)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        # the handler runs on the loop: the hold and the lock-out are taken at once
        loop.add_signal_handler(sig, session.request_stop, f"signal {sig.name}")
    try:
        await session.start()
    except OSError as exc:
        log.error("cannot start: %s", exc)
        return 1
    try:
        daemon = session.daemon
        # SIGHUP: read the --config file's [scene] again (the daemon says what came of it)
        loop.add_signal_handler(signal.SIGHUP, daemon.reload_scene, "signal SIGHUP")
        ihm, dreams = daemon.ihm_listener, daemon.dreams_listener
        log.info(
            "daemon running: IHM on %s:%s, DREAMS on %s:%s",
            ihm.address[0] if ihm.address else "?",
            ihm.port,
            dreams.address[0] if dreams.address else "?",
            dreams.port,
        )
        sim = session.simulator
        if sim is not None:
            log.info(
                "demo: simulated %s site on %s:%s; select it with: %s",
                session.config.demo.site,
                sim.host,
                sim.bound_port,
                demo_hint(session.config),
            )
        reason = await session.wait()
    finally:
        await session.stop()
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            loop.remove_signal_handler(sig)
    return 1 if reason.startswith("fatal") else 0


def demo_hint(config: Config) -> str:
    """The command that selects the demo's site on *this* daemon: its configuration file
    (without it, the hint would target the default port 7031, maybe someone else's daemon)
    and the demo's platform as ``SiteM`` (``10`` sets the eleven parameters, SPEC §2.3)."""
    site = PLATFORM_KEYS[config.demo.site]
    where = f" --config {shlex.quote(os.path.abspath(config.source))}" if config.source else ""
    return f'rx90tui ihm{where} "10 0 1 {site} 1 0 0 0 0 0 1 0"'


def cmd_daemon(args: argparse.Namespace) -> int:
    config = with_ros2(with_foxglove(load_with_robot(args), args), args)
    log_file = setup_logging_for(args, config)
    if log_file:
        log.info("logging to %s", log_file)
    return asyncio.run(run_daemon(config, demo=args.demo, record=_from_cwd(args.record)))


def _from_cwd(record: str | None) -> str | None:
    """``--record FILE`` is typed in a shell: relative to its working directory, as every
    command-line path (a console's recording goes into ``[record] directory`` instead)."""
    return os.path.abspath(record) if record else None
