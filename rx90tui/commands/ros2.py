"""``rx90tui ros2-sim``: the ROS 2 side of the cell, stood in for (:mod:`rx90tui.ros2.sim`)."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys
import threading

from rx90tui.commands.common import load, setup_logging, subcommand

log = logging.getLogger("rx90tui.ros2")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, cmd_ros2_sim)
    p.add_argument("--send", choices=("none", "pose", "twist"), default="none")
    p.add_argument(
        "--rate", type=float, default=100.0, metavar="HZ", help="messages a second (100)"
    )
    p.add_argument("--radius", type=float, default=0.03, metavar="M", help="circle radius (0.03 m)")
    p.add_argument("--period", type=float, default=8.0, metavar="S", help="one turn (8 s)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="then stop (0: never)")
    p.add_argument("--echo-hz", type=float, default=2.0, metavar="HZ", help="echo lines a second")
    p.add_argument("--domain", type=int, metavar="N", help="DDS domain ([ros2] domain_id)")


def cmd_ros2_sim(args: argparse.Namespace) -> int:
    """A ROS 2 user on DDS: echo joint_states, send master poses or servo twists.

    A DDS participant on the [ros2] network (domain, interfaces, namespace of --config)
    that echoes joint_states and, with --send, sends a circle of master_pose PoseStamped
    or servo/delta_twist_cmds TwistStamped. Needs pip install 'rx90tui[ros2]'."""
    from rx90tui.record.extras import MissingExtraError

    setup_logging(getattr(args, "verbose", False))
    checks = (
        (0 < args.rate <= 1000, "--rate must be within (0, 1000] Hz"),
        (0 <= args.radius <= 0.2, "--radius must be within [0, 0.2] m"),
        (0.5 <= args.period <= 600, "--period must be within [0.5, 600] s"),
        (args.duration >= 0, "--duration must be >= 0"),
        (0 < args.echo_hz <= 100, "--echo-hz must be within (0, 100]"),
        (args.domain is None or 0 <= args.domain <= 232, "--domain must be within 0..232"),
    )
    for ok, message in checks:
        if not ok:
            print(f"rx90tui ros2-sim: {message}", file=sys.stderr)
            return 2
    settings = load(args).ros2
    if args.domain is not None:
        settings = dataclasses.replace(settings, domain_id=args.domain)
    try:
        from rx90tui.ros2.dds import require_cyclonedds

        require_cyclonedds()
    except MissingExtraError as exc:
        print(f"rx90tui ros2-sim: {exc}", file=sys.stderr)
        return 1
    from rx90tui.ros2.sim import SimOptions, run_sim

    options = SimOptions(
        args.send, args.rate, args.radius, args.period, args.duration, args.echo_hz
    )
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    log.info(
        "ros2-sim on DDS domain %d: echoing joint_states%s",
        settings.domain_id,
        f", sending a {args.radius:g} m circle as {args.send}" if args.send != "none" else "",
    )
    echoed = run_sim(settings, options, sys.stdout, stop)
    log.info("ros2-sim done (%d joint_states lines)", echoed)
    return 0
