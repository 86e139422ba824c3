"""`rx90tui kin fk|ik`: the arm's kinematics from the command line.

    kin fk Q1 Q2 Q3 Q4 Q5 Q6 [--deg] [--json] [--config FILE]
    kin ik X Y Z PHI THETA PSI [--deg] [--all] [--near Q1..Q6] [--shoulder ..] [--elbow ..]
           [--wrist ..] [--json] [--config FILE]

Joints in the configured joint convention (V+ by default), rad (deg with --deg); x y z in m;
PHI THETA PSI roll pitch yaw (R = Rz(psi)·Ry(theta)·Rx(phi)), rad (deg with --deg). Poses are
of the tool (the flange unless a tool is configured) in the V+ World frame (origin at the
shoulder). Exit codes: 0 done, 1 no IK solution (the reason is printed), 2 bad usage or
configuration. Values in exponent notation with a minus sign (-1e-3) need `--` before the
positional values, as for any argparse command.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from rx90tui.arm import ik
from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.settings import ArmSettings
from rx90tui.commands.common import add_common_args, number_arg
from rx90tui.errors import ConfigError

EXIT_OK = 0
EXIT_NO_SOLUTION = 1
EXIT_USAGE = 2


_finite_float = number_arg()


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--deg", action="store_true", help="angles in degrees (default rad)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_common_args(parser)  # --config: the file whose [arm] table to use


def add_subcommands(subparsers: Any) -> None:
    """Register `fk` and `ik` on an argparse subparsers object (dest: kin_command)."""
    fk = subparsers.add_parser(
        "fk", help="tool pose for six joint values", description="Forward kinematics."
    )
    fk.add_argument("joints", nargs=6, type=_finite_float, metavar="Q", help="J1..J6")
    _add_common(fk)

    ik_parser = subparsers.add_parser(
        "ik", help="joint values for a tool pose", description="Inverse kinematics."
    )
    ik_parser.add_argument(
        "pose",
        nargs=6,
        type=_finite_float,
        metavar="V",
        help="X Y Z (m) PHI THETA PSI (roll pitch yaw)",
    )
    ik_parser.add_argument("--all", action="store_true", help="print every solution in range")
    ik_parser.add_argument(
        "--near",
        nargs=6,
        type=_finite_float,
        metavar="Q",
        help="current joints to choose the nearest solution from (default: the start pose)",
    )
    ik_parser.add_argument("--shoulder", choices=ik.SHOULDERS)
    ik_parser.add_argument("--elbow", choices=ik.ELBOWS)
    ik_parser.add_argument("--wrist", choices=ik.WRISTS)
    _add_common(ik_parser)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register `kin` (with `fk` and `ik` under it) on an argparse subparsers object."""
    kin = subparsers.add_parser("kin", help="forward and inverse kinematics of the arm")
    add_subcommands(kin.add_subparsers(dest="kin_command", required=True, metavar="{fk,ik}"))
    return kin


def build_parser() -> argparse.ArgumentParser:
    """Stand-alone parser: `python -m rx90tui.commands.kin fk|ik ...`."""
    parser = argparse.ArgumentParser(
        prog="python -m rx90tui.commands.kin", description="RX90 kinematics."
    )
    add_subcommands(parser.add_subparsers(dest="kin_command", required=True, metavar="{fk,ik}"))
    return parser


def _load_settings(config_path: str | None) -> ArmSettings:
    if config_path is None:
        return ArmSettings()
    from rx90tui.config import load_config

    return load_config(config_path).arm


def _angles_out(values_rad: Sequence[float], deg: bool) -> list[float]:
    return [math.degrees(v) if deg else float(v) for v in values_rad]


def _json_number(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _pose_report(model: ArmModel, q_user_rad: np.ndarray, deg: bool) -> dict[str, Any]:
    pose = model.fk(q_user_rad)
    x, y, z, phi, theta, psi = pose.to_xyz_rpy()
    _, _, _, zy, zp, zr = pose.to_xyz_zyz()
    return {
        "position_m": [x, y, z],
        "rpy": _angles_out((phi, theta, psi), deg),
        "zyz": _angles_out((zy, zp, zr), deg),
        "condition_number": _json_number(model.condition_number(q_user_rad)),
    }


def _fmt(values: Sequence[float], width: int = 11, digits: int = 6) -> str:
    return " ".join(f"{v:{width}.{digits}f}" for v in values)


def _run_fk(args: argparse.Namespace, model: ArmModel) -> int:
    unit = "deg" if args.deg else "rad"
    q = np.radians(args.joints) if args.deg else np.array(args.joints, dtype=float)
    report = _pose_report(model, q, args.deg)
    inside = model.within_limits(q)
    if args.json:
        out = {"joints": list(args.joints), "unit": unit, "within_ranges": inside, **report}
        print(json.dumps(out, allow_nan=False))
        return EXIT_OK
    print(f"joints ({unit}):              {_fmt(args.joints)}")
    print(f"x y z (m):                 {_fmt(report['position_m'])}")
    print(f"roll pitch yaw ({unit}):      {_fmt(report['rpy'])}")
    print(f"V+ y p r, Z-Y-Z ({unit}):     {_fmt(report['zyz'])}")
    cond = report["condition_number"]
    print(f"condition number:          {'inf (singular)' if cond is None else f'{cond:.2f}'}")
    if not inside:
        print("warning: outside the joint ranges: " + ", ".join(model.limit_violations(q)))
    return EXIT_OK


def _run_ik(args: argparse.Namespace, model: ArmModel) -> int:
    unit = "deg" if args.deg else "rad"
    x, y, z, *angles = args.pose
    rpy = np.radians(angles) if args.deg else np.array(angles, dtype=float)
    target = Pose.from_xyz_rpy(x, y, z, *rpy.tolist())
    if args.near is None:
        q_near = model.settings.start_pose_rad
    else:
        q_near = np.radians(args.near) if args.deg else np.array(args.near, dtype=float)
    config = {
        key: value
        for key, value in (
            ("shoulder", args.shoulder),
            ("elbow", args.elbow),
            ("wrist", args.wrist),
        )
        if value is not None
    }

    def joints_out(q_rad: np.ndarray) -> list[float]:
        return _angles_out(q_rad.tolist(), args.deg)

    solutions = ik.solve_all(model, target, reference_rad=q_near)
    q: np.ndarray | None = None
    failure: ik.IKError | None = None
    try:
        q = ik.solve_nearest(model, target, q_near, config=config)
    except ik.IKError as error:
        failure = error
    if failure is not None and not (args.all and solutions):
        if args.json:
            print(json.dumps({"error": type(failure).__name__, "reason": failure.reason}))
        else:
            print(f"no solution ({type(failure).__name__}): {failure.reason}", file=sys.stderr)
        return EXIT_NO_SOLUTION
    chosen: ik.IKSolution | None = None
    if q is not None:
        # solve_all and solve_nearest share the closed form; match the chosen one for its names.
        same = [s for s in solutions if np.allclose(s.q_rad, q, atol=1e-12)]
        chosen = same[0] if same else ik.IKSolution(q, "?", "?", "?")

    if args.json:
        out: dict[str, Any] = {"unit": unit}
        if chosen is None:
            out["error"] = type(failure).__name__
            out["reason"] = failure.reason if failure else ""
        else:
            out["joints"] = joints_out(chosen.q_rad)
            out["config"] = chosen.config
            out["condition_number"] = _json_number(model.condition_number(chosen.q_rad))
        if args.all:
            out["solutions"] = [
                {"joints": joints_out(s.q_rad), "config": s.config} for s in solutions
            ]
        print(json.dumps(out, allow_nan=False))
        return EXIT_OK
    if chosen is None:
        print(f"no chosen solution ({type(failure).__name__}): {failure.reason if failure else ''}")
    else:
        print(f"joints ({unit}): {_fmt(joints_out(chosen.q_rad))}   {chosen.label}")
        print(f"condition number: {model.condition_number(chosen.q_rad):.2f}")
    if args.all:
        print(f"all {len(solutions)} solutions within the joint ranges:")
        for s in solutions:
            print(f"  {_fmt(joints_out(s.q_rad))}   {s.label}")
    return EXIT_OK


def run(args: argparse.Namespace) -> int:
    """Execute a parsed `kin fk|ik` command; returns the exit code."""
    try:
        model = ArmModel(_load_settings(getattr(args, "config", None)))
    except ConfigError as error:
        print(f"configuration error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as error:
        print(f"cannot read the configuration: {error}", file=sys.stderr)
        return EXIT_USAGE
    if args.kin_command == "fk":
        return _run_fk(args, model)
    return _run_ik(args, model)


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point (python -m rx90tui.commands.kin)."""
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
