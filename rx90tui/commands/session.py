"""The session commands: ``rx90tui replay`` and ``rx90tui session info|export|plot``.

Each returns an exit code: 0 done, 1 the file could not be read or written, 2 bad arguments.
Recording itself is ``--record FILE`` on ``rx90tui`` and ``rx90tui daemon``.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from pathlib import Path

from rx90tui.commands.common import SITE_NUMBERS, listen_args, load, setup_logging, subcommand
from rx90tui.core.platforms import PLATFORM_KEYS
from rx90tui.record.extras import FOXGLOVE_EXTRA, PLOT_EXTRA
from rx90tui.record.format import SessionFormatError
from rx90tui.record.replay import MAX_SPEED


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    """Register ``replay`` and ``session`` (with ``info``, ``export``, ``plot``)."""
    p = subcommand(subparsers, cmd_replay)
    _session_file(p)
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="time scale: 2 twice as fast (default 1)",
    )
    listen_args(
        p,
        "port to listen on (default: the recorded site's port in --config, else in the "
        "session's header)",
    )
    p.add_argument(
        "--site",
        choices=sorted(SITE_NUMBERS),
        help="replay only this site's samples (default: all, in order)",
    )

    session = subparsers.add_parser(
        "session",
        help="inspect, export or plot a recorded session",
        description="Recorded session files.",
    )
    sub = session.add_subparsers(dest="session_command", metavar="ACTION", required=True)

    p = subcommand(sub, cmd_info)
    _session_file(p)

    p = subcommand(
        sub,
        cmd_export,
        help="joints and poses as CSV columns (PlotJuggler, spreadsheets); every event as MCAP "
        "(Foxglove); the cell's ROS 2 topics as rosbag2",
        description="--csv: one CSV row per joints or sample event, time first: t_s, wall_s, kind, "
        "commanded and measured q1..q6 (rad), site, site_time_s, x_m y_m z_m phi_rad theta_rad psi_rad "
        "(PlotJuggler opens it as is, t_s as the time axis). --mcap: every event on its own topic "
        "(/rx90/<kind>) with a JSON schema, the arm's link frames (/tf, foxglove.FrameTransforms) from "
        f"the model's forward kinematics and the URDF, for Foxglove; needs {FOXGLOVE_EXTRA}. "
        "--rosbag2: a rosbag2 directory for ros2 bag play (docs/ros2.md); needs "
        "pip install 'rx90tui[ros2]'.",
    )
    _session_file(p)
    p.add_argument("--csv", metavar="OUT", help="CSV file to write ('-': standard output)")
    p.add_argument("--mcap", metavar="OUT", help="MCAP file to write (overwritten)")
    p.add_argument(
        "--rosbag2",
        metavar="DIR",
        help="rosbag2 directory to write (new; MCAP storage, ros2msg schemas, cdr messages): "
        "/joint_states, /tf, /tf_static, /robot_description, /diagnostics, /rx90/master_pose, "
        "for ros2 bag play; needs pip install 'rx90tui[ros2]'",
    )

    p = subcommand(
        sub,
        cmd_plot,
        help="joints versus time, to an SVG or PNG file (matplotlib)",
        description="Plot the measured (solid) and commanded (dashed) joints, in degrees, versus time, "
        "and the master site's hand position live (solid) and delayed by Retard (dashed) when the "
        "session has samples; safety events are marked in red. The output's extension (.svg or .png) "
        f"picks the format. Drawn by matplotlib: {PLOT_EXTRA}.",
    )
    _session_file(p)
    p.add_argument(
        "--out", required=True, metavar="PNG_OR_SVG", help="image file to write (.svg or .png)"
    )


def _session_file(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="session file (as given to --record)")


def _fail(command: str, message: str, code: int = 1) -> int:
    print(f"rx90tui {command}: {message}", file=sys.stderr)
    return code


def _report_problems(command: str, problems: list) -> None:
    for problem in problems:
        print(f"rx90tui {command}: warning: {problem}", file=sys.stderr)


def cmd_info(args: argparse.Namespace) -> int:
    """Duration, counts by event kind, parameter timeline, safety events.

    Summarise a session: duration, events by kind, the parameters at start and every
    change with its source, platform changes, move outcomes, rejected lines, safety
    events."""
    from rx90tui.record.session import format_summary, summarize

    try:
        summary = summarize(args.file)
    except SessionFormatError as exc:
        return _fail("session info", str(exc))
    sys.stdout.write(format_summary(summary))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    if not args.csv and not args.mcap and not args.rosbag2:
        return _fail("session export", "give --csv OUT, --mcap OUT and/or --rosbag2 DIR", 2)
    if args.csv == "-" and args.mcap == "-":
        return _fail("session export", "--mcap cannot write to standard output", 2)
    if args.csv:
        code = _export_csv(args)
        if code:
            return code
    if args.mcap:
        code = _export_mcap(args)
        if code:
            return code
    return _export_rosbag2(args) if args.rosbag2 else 0


def _export_rosbag2(args: argparse.Namespace) -> int:
    from rx90tui.ros2.rosbag import export_rosbag2

    def export():
        config = load(args)
        return export_rosbag2(args.file, args.rosbag2, config.arm, config.scene)

    return _export_messages(args.rosbag2, f"the rosbag2 directory {args.rosbag2}", export)


def _export_messages(out: str, where: str, export, sdk_error: type[Exception] = OSError) -> int:
    """Run ``export`` (MCAP or rosbag2), then say how many messages went ``where``; a missing
    extra, a bad session, an existing output or a write error is one line, exit 1."""
    from rx90tui.record.extras import MissingExtraError

    try:
        report = export()
    except (MissingExtraError, SessionFormatError, FileExistsError) as exc:
        return _fail("session export", str(exc))
    except OSError as exc:
        return _fail("session export", f"cannot write {out}: {exc.strerror or exc}")
    except sdk_error as exc:  # the MCAP SDK's writer reports I/O failures as RuntimeError
        return _fail("session export", f"cannot write {out}: {exc}")
    _report_problems("session export", report.problems)
    print(
        f"{report.messages} messages on {len(report.counts)} topics written to {where} "
        f"(frames from {report.arm_note})",
        file=sys.stderr,
    )
    return 0


def _export_csv(args: argparse.Namespace) -> int:
    from rx90tui.record.session import export_csv

    try:
        if args.csv == "-":
            rows, problems = export_csv(args.file, sys.stdout)
        else:
            with open(args.csv, "w", encoding="utf-8", newline="") as out:
                rows, problems = export_csv(args.file, out)
    except SessionFormatError as exc:
        return _fail("session export", str(exc))
    except OSError as exc:
        return _fail("session export", f"cannot write {args.csv}: {exc.strerror or exc}")
    _report_problems("session export", problems)
    if args.csv != "-":
        print(f"{rows} rows written to {args.csv}", file=sys.stderr)
    return 0


def _export_mcap(args: argparse.Namespace) -> int:
    from rx90tui.record.mcap_export import export_mcap

    if args.mcap == "-":
        return _fail("session export", "--mcap needs a file (MCAP is written with seeks)", 2)

    def export():
        config = load(args)
        return export_mcap(args.file, args.mcap, config.arm, config.scene)

    return _export_messages(args.mcap, args.mcap, export, RuntimeError)


def cmd_plot(args: argparse.Namespace) -> int:
    from rx90tui.record.extras import MissingExtraError
    from rx90tui.record.plot import plot_session

    if Path(args.out).suffix.lower() not in (".svg", ".png"):
        return _fail("session plot", f"--out must end in .svg or .png, got {args.out!r}", 2)
    try:
        points = plot_session(args.file, args.out)
    except MissingExtraError as exc:
        return _fail("session plot", str(exc))
    except SessionFormatError as exc:
        return _fail("session plot", str(exc))
    except ValueError as exc:
        return _fail("session plot", str(exc))
    except OSError as exc:
        return _fail("session plot", f"cannot write {args.out}: {exc.strerror or exc}")
    print(f"{points} joint samples plotted to {args.out}", file=sys.stderr)
    return 0


def _replay_port(
    args: argparse.Namespace, site: int | None, recorded_port: int | None
) -> int | None:
    if args.port is not None:
        return args.port
    if getattr(args, "config", None) and site is not None:
        from rx90tui.config import load_config

        names = {number: name for name, number in PLATFORM_KEYS.items()}
        platform = load_config(getattr(args, "config", None)).platforms.get(names[site])
        if platform is not None:
            return platform[1]
    return recorded_port


def cmd_replay(args: argparse.Namespace) -> int:
    """Serve a recorded session's master-site samples as a P1 master site.

    Serve the master-site sample lines of a recorded session, as received, at their
    recorded timing (divided by --speed), as a P1 master site: point the daemon's site
    platform at --host/--port and select that site. Streaming starts when the first
    client connects; the command ends when every line is sent."""
    from rx90tui.record.replay import load_samples, run_replay

    setup_logging(getattr(args, "verbose", False))
    if not 0.0 < args.speed <= MAX_SPEED:
        return _fail("replay", f"--speed must be within (0, {MAX_SPEED:g}], got {args.speed:g}", 2)
    if args.port is not None and not 1 <= args.port <= 65535:
        return _fail("replay", f"--port must be within 1..65535, got {args.port}", 2)
    try:
        samples = load_samples(args.file, SITE_NUMBERS[args.site] if args.site else None)
    except SessionFormatError as exc:
        return _fail("replay", str(exc))
    if not samples.lines:
        return _fail("replay", f"{args.file} holds no master-site samples to replay")
    if samples.problems:
        logging.getLogger("rx90tui.replay").warning("%d damaged lines skipped", samples.problems)
    port = _replay_port(args, samples.site, samples.recorded_port())
    if port is None:
        return _fail("replay", "no port: give --port (the session's header does not say)", 2)
    try:
        return asyncio.run(run_replay(samples, args.host, port, args.speed))
    except KeyboardInterrupt:
        return 0


__all__ = ["add_parsers", "cmd_export", "cmd_info", "cmd_plot", "cmd_replay"]
