"""Stand-ins for the cell's other machines: ``rx90tui site-sim`` (a simulated master site)."""

from __future__ import annotations

import argparse
import asyncio
import sys

from rx90tui.commands.common import SITE_NUMBERS, add_common_args, port_arg, setup_logging


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("site-sim", help="a stand-alone simulated master site (P1 server)")
    add_common_args(p)
    p.add_argument("site", choices=sorted(SITE_NUMBERS), help="which tracker it stands for")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=port_arg, required=True, help="port to listen on")
    p.add_argument(
        "--rate",
        type=float,
        default=100.0,
        metavar="HZ",
        help="pose lines per second (default 100)",
    )
    p.set_defaults(func=cmd_site_sim)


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
