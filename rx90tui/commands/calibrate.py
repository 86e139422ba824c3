"""``rx90tui calibrate SITE --session FILE``: register a tracker to the robot (the original's
``rx90RTLtoSNA``) from a recorded session, and write the result as ``[teleop.calibration.SITE]``.

The procedure: fix the tracker's sensor to the tool, record a session (``--record FILE``)
while the arm stands still at N ≥ 4 well-spread positions (move orders ``10000`` or the
operator moving it), each for a second or more, with the site selected or not (the samples of
a connected site are recorded either way). The session holds both the site's samples and the
arm's measured joints; this command finds the still instants, solves, and reports.

Exit status: 0 solved (and written with ``--write``); 1 refused (too few still instants, a
degenerate set, a residual over ``--max-rms-mm``, a file that cannot be read or written);
2 bad arguments or configuration.
"""

from __future__ import annotations

import argparse
import sys
import time

from rx90tui.calibration.config_file import CalibrationWriteError, write_calibration
from rx90tui.calibration.session import calibrate_session
from rx90tui.commands.common import SITE_NUMBERS, load, subcommand


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, cmd_calibrate)
    p.add_argument("site", choices=sorted(SITE_NUMBERS), help="the tracker to register")
    p.add_argument("--session", required=True, metavar="FILE", help="the recorded session")
    p.add_argument(
        "--offset",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="the sensor's position in the flange frame (m), when known",
    )
    p.add_argument(
        "--still",
        type=float,
        default=1.0,
        metavar="S",
        help="the arm counts as standing still after this long (s, default 1)",
    )
    p.add_argument(
        "--max-rms-mm",
        type=float,
        default=5.0,
        metavar="MM",
        help="refuse a solution whose position residual RMS is larger (default 5 mm)",
    )
    p.add_argument("--write", action="store_true", help="write the result into the --config file")


def _fail(message: str, code: int = 1) -> int:
    print(f"rx90tui calibrate: {message}", file=sys.stderr)
    return code


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Register a tracker to the robot from a recorded session ([teleop.calibration]).

    Solve the tracker frame's pose in World from the still instants of a recorded
    session (the site's samples and the arm's measured joints): by point registration
    when the sensor's offset on the flange is known (--offset), else as the hand-eye
    problem A·Y = X·B. Prints the residual per still instant and overall; --write puts
    the result into the --config file (the previous one kept as FILE.bak)."""
    config = load(args)
    config_path = getattr(args, "config", None)
    if args.write and not config_path:
        return _fail("--write needs --config FILE (the file to write the result into)", 2)
    if not 0.05 <= args.still <= 600:
        return _fail("--still must be within [0.05, 600] s", 2)
    result = calibrate_session(
        args.session,
        args.site,
        config.arm,
        offset_m=args.offset,
        still_s=args.still,
        max_rms_m=args.max_rms_mm / 1000,
    )
    for reason in result.skipped:
        print(f"skipped: {reason}")
    if result.registration is None:
        return _fail(result.refusal or "no solution")
    print("\n".join(result.report_lines()))
    if result.refusal_kind == "residual":
        reg = result.registration
        return _fail(
            f"residual {1000 * reg.rms_position_m:.2f} mm RMS over --max-rms-mm "
            f"{args.max_rms_mm:g}: not written (a pair taken while something moved, or a "
            "wrong --offset)"
        )
    print("\n".join(result.table_lines()))
    if args.write:
        xyz, rpy = result.registration.xyz_rpy()
        comment = result.comment(time.strftime("%Y-%m-%d %H:%M"))
        try:
            backup = write_calibration(config_path, args.site, xyz, rpy, comment)
        except CalibrationWriteError as exc:
            return _fail(str(exc))
        print(f"written into {config_path} (previous file: {backup})")
    return 0
