"""Stand-ins for the cell's other machines: ``rx90tui site-sim`` (a simulated master site)."""

from __future__ import annotations

import argparse
import asyncio
import sys

from rx90tui.commands.common import SITE_NUMBERS, listen_args, setup_logging, subcommand


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, cmd_site_sim, help="a stand-alone simulated master site (P1 server)")
    p.add_argument("site", choices=sorted(SITE_NUMBERS), help="which tracker it stands for")
    listen_args(p, "port to listen on", required=True)
    p.add_argument(
        "--rate",
        type=float,
        default=100.0,
        metavar="HZ",
        help="pose lines per second (default 100)",
    )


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
