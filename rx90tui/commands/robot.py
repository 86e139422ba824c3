"""Stand-ins for the real arm's controllers: ``rx90tui vplus-sim`` (a Stäubli V+ controller on
a pseudo-terminal, for ``--robot vplus``) and ``rx90tui stream-sim`` (a real-time controller's
setpoint server, for ``--robot stream``)."""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import signal
import sys
import threading

from rx90tui.commands.common import listen_args, setup_logging, subcommand

log = logging.getLogger("rx90tui")

#: Baud rates the emulator times its bytes at (as ``[robot] baud``).
BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, cmd_vplus_sim)
    p.add_argument(
        "--baud",
        type=int,
        default=9600,
        choices=BAUDS,
        metavar="N",
        help="every byte takes 10 bit times at this rate, as on the 8N1 line (default 9600)",
    )
    p.add_argument("--powered", action="store_true", help="start with arm power on")
    p.add_argument("--calibrated", action="store_true", help="start calibrated")
    p.add_argument("--lf", action="store_true", help="end output lines with LF only (default CRLF)")
    p.add_argument(
        "--no-echo", action="store_true", help="do not echo commands (a terminal with echo off)"
    )
    p.add_argument(
        "--misread",
        action="store_true",
        help="answer 'do set' and moves of unknown variables with text but no '*' (a "
        "controller that misread a command)",
    )
    p.add_argument(
        "--link",
        metavar="PATH",
        help="also make PATH a symbolic link to the pseudo-terminal (a stable name across "
        "restarts; replaced if it is a link, refused if it is anything else)",
    )
    p.add_argument(
        "--power-press",
        type=float,
        default=1.0,
        metavar="S",
        help="seconds until the emulated HIGH POWER button is pressed after 'en po' (default 1)",
    )

    p = subcommand(sub, cmd_stream_sim)
    listen_args(p, "port to listen on (0: any free)", required=True)
    p.add_argument(
        "--rate", type=float, default=250.0, metavar="HZ", help="measured lines a second (250)"
    )
    p.add_argument(
        "--units", choices=("rad", "deg"), default="rad", help="joints on the wire (rad)"
    )


class _Signals:
    """SIGINT/SIGTERM caught from construction on (before the path is printed, so that a
    signal sent as soon as it is read is not lost); :meth:`wait` blocks until one comes."""

    def __init__(self) -> None:
        self.got: list[str] = []
        self._done = threading.Event()
        self._previous = {
            sig: signal.signal(sig, self._handler) for sig in (signal.SIGINT, signal.SIGTERM)
        }

    def _handler(self, signum: int, _frame: object) -> None:
        self.got.append(signal.Signals(signum).name)
        self._done.set()

    def wait(self) -> str:
        """The first signal's name; the previous handlers are back."""
        try:
            while not self._done.wait(0.5):  # a timed wait: the handler runs between waits
                pass
        finally:
            for sig, old in self._previous.items():
                signal.signal(sig, old)
        return self.got[0]


def cmd_vplus_sim(args: argparse.Namespace) -> int:
    """An emulated V+ controller on a pseudo-terminal (stand-in for --robot vplus).

    Create a pseudo-terminal, print its path, and answer on it as a Stäubli V+
    controller's monitor terminal does (echo, '.' prompt, '*' errors, en po / dis po,
    calibrate, speed, where, tool / listl, do move / do moves blocking until the motion
    is done, Ctrl-C aborting it, abort, ex rx90stream) until Ctrl-C or SIGTERM. Point
    the cell at it: rx90tui daemon --robot vplus --device PATH."""
    from rx90tui.sim.vplus_sim import VPlusEmulator

    setup_logging(getattr(args, "verbose", False))
    if not 0.0 <= args.power_press <= 60.0:
        print("rx90tui vplus-sim: --power-press must be within [0, 60] s", file=sys.stderr)
        return 2
    signals = _Signals()
    emu = VPlusEmulator(
        baud=args.baud,
        powered=args.powered,
        calibrated=args.calibrated,
        power_press_s=args.power_press,
        line_ending="\n" if args.lf else "\r\n",
        echo=not args.no_echo,
        misread=args.misread,
    ).start()
    try:
        if args.link:
            problem = _make_link(args.link, emu.path)
            if problem:
                print(f"rx90tui vplus-sim: --link {args.link}: {problem}", file=sys.stderr)
                return 2
        print(emu.path, flush=True)
        log.info(
            "vplus-sim: emulated V+ controller on %s (%d baud, power %s, %s); "
            "use: rx90tui daemon --robot vplus --device %s",
            emu.path,
            args.baud,
            "on" if args.powered else "off",
            "calibrated" if args.calibrated else "not calibrated",
            emu.path,
        )
        why = signals.wait()
        log.info("vplus-sim: %s: stopping (%d commands received)", why, len(emu.commands))
    finally:
        emu.stop()
        if args.link and os.path.islink(args.link) and os.readlink(args.link) == emu.path:
            os.unlink(args.link)
    return 0


def _make_link(link: str, target: str) -> str | None:
    """``link`` → ``target`` (a symbolic link, replacing an old one); the problem, if any."""
    if os.path.lexists(link) and not os.path.islink(link):
        return "exists and is not a symbolic link: not replaced"
    try:
        if os.path.islink(link):
            os.unlink(link)
        os.symlink(target, link)
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


async def _serve_stream(args: argparse.Namespace) -> str:
    from rx90tui.sim.stream_sim import StreamControllerSim

    sim = await StreamControllerSim(
        args.host, args.port, rate_hz=args.rate, units=args.units
    ).start()
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    got: list[str] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, lambda s=sig: (got.append(s.name), stop.set()))
    try:
        print(f"{args.host}:{sim.bound_port}", flush=True)
        await stop.wait()
    finally:
        await sim.stop()
    log.info("stream-sim: %s: stopping (%d setpoints received)", got[0], len(sim.setpoints))
    return got[0]


def cmd_stream_sim(args: argparse.Namespace) -> int:
    """A real-time controller's setpoint server (stand-in for --robot stream).

    Listen for the cell's setpoint lines (time and six joints), move an emulated arm
    toward them within VMAX, and send its measured joints back the same way at --rate
    Hz, until Ctrl-C or SIGTERM. Point the cell at it: rx90tui daemon --robot stream
    --host H --port P."""
    setup_logging(getattr(args, "verbose", False))
    if not 0 < args.rate <= 5000:
        print("rx90tui stream-sim: --rate must be within (0, 5000] Hz", file=sys.stderr)
        return 2
    try:
        asyncio.run(_serve_stream(args))
    except OSError as exc:
        print(
            f"rx90tui stream-sim: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr
        )
        return 1
    return 0
