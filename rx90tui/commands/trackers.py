"""The master-site drivers as commands: ``fob``, ``spacemouse``, and their stand-ins
``fob-sim`` (an emulated Bird on a pty) and ``spnav-sim`` (a spacenavd socket).

Each driver is a P1 server (127.0.0.1 unless ``--host``; its port from ``--port``, else the
platform's port in ``--config``), runs until SIGINT/SIGTERM, and keeps running through a
missing, busy or unplugged device, saying why in the log.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import os
import signal
import sys

from rx90tui.commands.common import listen_args, load, setup_logging_for, subcommand


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = _driver(sub, cmd_fob, "Flock of Birds driver: a Bird on a serial port, served as P1", "fob")
    p.add_argument("--device", required=True, help="serial port of the Bird (e.g. /dev/ttyS0)")
    p.add_argument("--baud", type=int, default=115200, help="as the Bird's DIP switches (115200)")
    p.add_argument(
        "--range",
        type=int,
        choices=(36, 72, 144),
        default=36,
        help="transmitter range, inches: 36 standard, 72, 144 Extended Range (default 36)",
    )
    p.add_argument(
        "--silent",
        type=float,
        default=1.0,
        metavar="S",
        help="report the Bird silent after S s without a record (default 1)",
    )
    p.add_argument(
        "--max-speed",
        type=float,
        default=3.0,
        metavar="M_S",
        help="reject a record farther from the last one than a hand moves at M_S m/s "
        "(default 3): the protocol has no checksum, line noise can look like a record",
    )
    p.add_argument(
        "--max-turn-rate",
        type=float,
        default=20.0,
        metavar="RAD_S",
        help="reject a record turned from the last one faster than RAD_S rad/s (default 20)",
    )
    p.add_argument(
        "--bird-rate",
        type=float,
        default=100.0,
        metavar="HZ",
        help="the Bird's measurement rate (default 100): the time between two records, "
        "for the speed check",
    )

    p = _driver(sub, cmd_spacemouse, "3D mouse driver: spacenavd or evdev, served as P1", "souris")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--spnav", metavar="SOCKET", help="spacenavd's socket (the default source)")
    src.add_argument("--evdev", metavar="DEVICE", help="the puck's /dev/input/eventN")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="lines/s (100)")
    p.add_argument("--translation-gain", type=float, default=0.10, metavar="M_S",
                   help="m/s at full deflection (0.10)")  # fmt: skip
    p.add_argument("--rotation-gain", type=float, default=0.5, metavar="RAD_S",
                   help="rad/s at full deflection (0.5)")  # fmt: skip
    p.add_argument("--full-scale", type=float, default=350.0,
                   help="device units at full deflection (350)")  # fmt: skip
    p.add_argument("--dead-zone", type=int, default=15, help="device units ignored (15)")
    p.add_argument("--axes", default="x,y,z,rx,ry,rz",
                   help="puck axis (and sign) for x y z phi theta psi (x,y,z,rx,ry,rz)")  # fmt: skip
    p.add_argument("--box", type=float, default=0.15, metavar="M",
                   help="the position stays within ±M of its start (0.15)")  # fmt: skip
    p.add_argument("--max-angle", type=float, default=0.6, metavar="RAD",
                   help="roll, pitch, yaw stay within ±RAD of the start (0.6)")  # fmt: skip
    p.add_argument("--recentre-button", type=int, default=0, metavar="N", help="(0)")
    p.add_argument("--mode-button", type=int, default=1, metavar="N",
                   help="cycles both / translation only / rotation only (1)")  # fmt: skip

    p = subcommand(sub, cmd_fob_sim, help="an emulated Flock of Birds on a pseudo-terminal")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="records/s (100)")
    p.add_argument("--range", type=int, choices=(36, 72, 144), default=36)
    p.add_argument("--link", metavar="PATH", help="also a symlink PATH to the pty")
    p.add_argument(
        "--noise-every",
        type=int,
        default=0,
        metavar="N",
        help="line noise: about one record in N gets a burst of 20 random bytes before or "
        "inside it (default 0: none)",
    )

    p = subcommand(sub, cmd_spnav_sim, help="a spacenavd stand-in on a UNIX socket")
    p.add_argument("--socket", required=True, metavar="PATH", help="the socket to create")


def _driver(
    sub: argparse._SubParsersAction, func, help: str, platform: str
) -> argparse.ArgumentParser:
    """A tracker's driver: it serves the ``platform`` slot's P1 lines."""
    p = subcommand(sub, func, help, log_file=True)
    listen_args(p, f"port to listen on (default: [platforms.{platform}] port)")
    p.add_argument("--save", metavar="FILE", help="also write every line streamed to FILE")
    p.set_defaults(platform=platform)
    return p


async def _serve(name: str, args: argparse.Namespace, make_driver) -> int:
    from rx90tui.drivers.stream import P1Stream

    stream = P1Stream(name, args.host, args.port, save=args.save)
    try:
        await stream.start()
    except OSError as exc:
        what = f"save file {args.save}" if isinstance(exc, FileExistsError) else "listen"
        print(f"rx90tui {name}: cannot start ({what}): {exc}", file=sys.stderr)
        return 1
    driver = make_driver(stream)
    await driver.start()
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        await stop.wait()
    finally:
        await driver.stop()
        await stream.stop()
        stream.log.info("stopped after %d lines", stream.sent)
    return 0


def _port(args: argparse.Namespace) -> None:
    if args.port is None:
        args.port = load(args).platforms[args.platform][1]


def cmd_fob(args: argparse.Namespace) -> int:
    from rx90tui.drivers.fob import FobDriver

    setup_logging_for(args, load(args))
    _port(args)
    positive = (args.baud, args.silent, args.max_speed, args.max_turn_rate, args.bird_rate)
    if not all(math.isfinite(v) and v > 0 for v in positive):
        print(
            "rx90tui fob: --baud, --silent, --max-speed, --max-turn-rate and --bird-rate must "
            "be positive",
            file=sys.stderr,
        )
        return 2
    return asyncio.run(
        _serve(
            "fob",
            args,
            lambda stream: FobDriver(
                stream,
                args.device,
                baud=args.baud,
                range_in=args.range,
                silent_s=args.silent,
                max_speed_m_s=args.max_speed,
                max_turn_rad_s=args.max_turn_rate,
                rate_hz=args.bird_rate,
            ),
        )
    )


def cmd_spacemouse(args: argparse.Namespace) -> int:
    from rx90tui.drivers.spacemouse import DEFAULT_SPNAV_SOCKET, SpaceMouseDriver, settings_from

    setup_logging_for(args, load(args))
    _port(args)
    try:
        settings = settings_from(
            args.translation_gain,
            args.rotation_gain,
            args.dead_zone,
            args.axes,
            args.box,
            args.max_angle,
            args.full_scale,
            args.recentre_button,
            args.mode_button,
        )
        if not 0 < args.rate <= 1000:
            raise ValueError(f"--rate must be within (0, 1000] Hz, got {args.rate}")
    except ValueError as exc:
        print(f"rx90tui spacemouse: {exc}", file=sys.stderr)
        return 2
    # libspnav's own override, so the driver finds the socket the desktop's programs use.
    default_socket = os.environ.get("SPNAV_SOCKET", DEFAULT_SPNAV_SOCKET)
    spnav = None if args.evdev else (args.spnav or default_socket)
    return asyncio.run(
        _serve(
            "spacemouse",
            args,
            lambda stream: SpaceMouseDriver(
                stream, spnav=spnav, evdev=args.evdev, settings=settings, rate_hz=args.rate
            ),
        )
    )


def cmd_fob_sim(args: argparse.Namespace) -> int:
    from rx90tui.sim.fob_sim import serve_forever

    setup_logging_for(args, load(args))
    if not 0 < args.rate <= 1000:
        print("rx90tui fob-sim: --rate must be within (0, 1000] Hz", file=sys.stderr)
        return 2
    if args.noise_every < 0:
        print("rx90tui fob-sim: --noise-every must be 0 (none) or more", file=sys.stderr)
        return 2
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(
            _until_signal(serve_forever(args.rate, args.range, args.link, args.noise_every))
        )
    return 0


def cmd_spnav_sim(args: argparse.Namespace) -> int:
    from rx90tui.sim.spnav_sim import serve_forever

    setup_logging_for(args, load(args))
    try:
        with contextlib.suppress(KeyboardInterrupt):
            asyncio.run(_until_signal(serve_forever(args.socket)))
    except OSError as exc:
        print(f"rx90tui spnav-sim: cannot listen on {args.socket}: {exc}", file=sys.stderr)
        return 1
    return 0


async def _until_signal(coro) -> None:
    """Run ``coro`` until SIGINT/SIGTERM, then cancel it (its clean-up runs)."""
    task = asyncio.ensure_future(coro)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, task.cancel)
    with contextlib.suppress(asyncio.CancelledError):
        await task
