"""``rx90tui optotrak``: the Optotrak master-site driver (the original's ``OptoSocket`` /
``OptoRepere``): a rigid body's frame, fitted on whichever markers are visible, served as P1.

Exit status: 0 stopped (Ctrl-C / SIGTERM) or the replay ended; 1 it could not start (port in
use, a save file exists or cannot be made, replay file unreadable); 2 bad arguments or
configuration.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime
import signal
import sys

from rx90tui.commands.common import listen_args, load, setup_logging, subcommand
from rx90tui.drivers.optotrak import (
    SAMPLE_MARKERS,
    BodyLayout,
    MarkerRecorder,
    MarkerSource,
    OptotrakDriver,
    ReplaySource,
    load_layout_file,
)
from rx90tui.drivers.stream import P1Stream
from rx90tui.sim.optotrak_sim import SimulatedSource, default_simulator


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, cmd_optotrak)
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--replay",
        metavar="MARKERS_FILE",
        help=f"replay a marker file (one ships with rx90tui: {SAMPLE_MARKERS})",
    )
    source.add_argument(
        "--simulate", action="store_true", help="a simulated body, with occlusions and noise"
    )
    p.add_argument(
        "--rate",
        type=float,
        metavar="HZ",
        help="frames per second (default 100; with --replay, 0: as fast as possible)",
    )
    p.add_argument("--layout", metavar="FILE", help="body layout file (config/optotrak_*.toml)")
    listen_args(p, "port to listen on (default 5001)", port=5001)
    p.add_argument("--save", metavar="FILE", help="also write every streamed line to FILE (new)")
    p.add_argument(
        "--save-markers",
        metavar="FILE",
        help="also write every marker frame received to FILE (new), as a marker file that "
        "--replay replays to the same poses",
    )
    p.add_argument("--seed", type=int, help=argparse.SUPPRESS)  # repeatable simulations (tests)


def cmd_optotrak(args: argparse.Namespace) -> int:
    """The Optotrak driver: a rigid body's frame from its visible markers, as a P1 site.

    Fit the configured rigid body ([optotrak] markers_mm, or --layout FILE) on the
    visible markers of each frame and stream its pose as P1 lines (s, m, rad) to every
    client. A frame with fewer than 3 usable markers, or a poor fit, streams nothing and
    is reported. Marker source: --replay FILE (the marker-file format: docs/trackers.md,
    "Optotrak") or --simulate."""
    setup_logging(getattr(args, "verbose", False))
    layout: BodyLayout = load_layout_file(args.layout) if args.layout else load(args).optotrak
    rate = 100.0 if args.rate is None else args.rate
    if not (0 <= rate <= 10_000) or (rate == 0 and not args.replay):
        print(
            "rx90tui optotrak: --rate must be within (0, 10000] Hz (0: --replay only)",
            file=sys.stderr,
        )
        return 2
    source: MarkerSource
    if args.replay:
        try:
            open(args.replay, "rb").close()
        except OSError as exc:
            print(
                f"rx90tui optotrak: cannot read {args.replay}: {exc.strerror or exc}",
                file=sys.stderr,
            )
            return 1
        source = ReplaySource(args.replay, layout.count, rate)
    else:
        source = SimulatedSource(default_simulator(layout, args.seed), rate)
    stream = P1Stream("optotrak", args.host, args.port, save=args.save)
    saver = None
    if args.save_markers:
        try:
            saver = MarkerRecorder.create(
                args.save_markers, _markers_header(args, layout), stream.log
            )
        except OSError as exc:
            print(
                f"rx90tui optotrak: cannot save markers to {args.save_markers}: "
                f"{exc.strerror or exc}",
                file=sys.stderr,
            )
            return 1
    driver = OptotrakDriver(layout, source, stream, save_markers=saver)
    status = 0
    try:
        status = asyncio.run(_serve(stream, driver))
    except KeyboardInterrupt:
        pass
    finally:
        if saver is not None and status != 0 and saver.frames == 0:
            saver.discard()  # it could not start: no empty file to refuse the next try
        elif saver is not None:
            saver.close()
    return status


def _markers_header(args: argparse.Namespace, layout: BodyLayout) -> str:
    """What a saved marker file says of itself (``#`` lines, skipped by ``--replay``)."""
    source = f"--replay {args.replay}" if args.replay else "--simulate (rx90tui's simulator)"
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    return (
        f"rx90tui optotrak --save-markers: the marker frames received from {source}, "
        f"{started}\n"
        f"replay: rx90tui optotrak --replay FILE (a body of {layout.count} markers: the "
        "layout it was recorded with)\n"
        "one frame a line: time x1 y1 z1 ... xN yN zN (s, mm); a missing marker as the "
        "source gave it (-3.697e28 or nan)"
    )


async def _run(stream: P1Stream, driver: OptotrakDriver) -> None:
    """A replay waits for its first client (a daemon gets the whole file, as ``rx90tui
    replay`` does); a live source streams at once."""
    if isinstance(driver.source, ReplaySource):
        stream.log.info("the replay starts when the first client connects")
        await stream.server.first_client.wait()
    await driver.run()


async def _serve(stream: P1Stream, driver: OptotrakDriver) -> int:
    try:
        await stream.start()
    except OSError as exc:
        print(f"rx90tui optotrak: cannot start: {exc.strerror or exc}", file=sys.stderr)
        return 1
    stream.log.info(
        "body of %d markers (fit: at most %g mm RMS)",
        driver.layout.count,
        driver.layout.max_rms_mm,
    )
    loop = asyncio.get_running_loop()
    task = asyncio.ensure_future(_run(stream, driver))
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, task.cancel)
    try:
        await task
    except asyncio.CancelledError:
        stream.log.info("stopping (signal)")
    finally:
        await stream.stop()
    return 0
