"""Benchmark: the collision checks of issue 20, and the closed-form IK against DLS, in µs.

Run from the repository root:  PYTHONPATH=. python bench/collision.py [--n 2000] [--seed 1]

- the per-cycle query (:meth:`CollisionModel.proximity`: every checked pair, self and scene,
  the nearest named) at random configurations within the joint ranges, for the default scene
  (the table) and for a 20-obstacle scene (the table and 19 boxes, cylinders and planes
  around the arm, none overlapping it at READY);
- teleoperation's per-sample cost with the checks on: the proximity now and at the target,
  and the path check of the generator's preview (the sweep bound, then sampling where it is
  not enough: ``teleop.follow.path_contact``), on a hand streaming at 100 Hz around the
  start pose;
- the path check of a typical move order (start pose → a pose 90° round J1, 1.5 s) and of a
  straight line, with the number of configurations checked;
- teleoperation's whole per-sample CPU (``Teleoperation.on_sample``, thread time) with the
  checks on, on the simulated clock: the motion controller and the simulated arm running,
  the hand of ``bench/latency.py`` (a ±5 mm wiggle for 0.4 s of each second, at rest, a 1 cm
  step), the moving samples apart (the ones sample → target measures); ``--pipeline-s``;
  then the moving samples again, back to back and 10 ms of real time apart (a 100 Hz
  tracker's, as they reach the daemon: on this VM a step after 10 ms of other work costs
  about twice one just after the last, the caches' doing), each with the follow step's
  bounds and without them (the exact baseline: a decomposition of the Jacobian and the
  Jacobian for the stopping distance every sample), ``--rounds`` alternated rounds of
  ``--gap-run-s`` simulated seconds;
- the closed-form IK (nearest, verified by FK) against damped least squares from the start
  pose, on the same poses, interleaved in blocks so a change of load falls on both alike;
  each pose is solved ``--repeat`` times in a row by each and its least time kept (on a
  shared machine a call preempted by a neighbour takes milliseconds: the least of a few is
  the solver's own cost, the mean of all is mostly the neighbours'); and, in a third turn of
  each block, the closed form without its FK check, for what the check costs.

Percentiles are of wall-clock time (perf_counter_ns) per call; keep runs short (seconds).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from rx90tui.arm import ik
from rx90tui.arm.cartesian import plan_cartesian_move
from rx90tui.arm.collision import PATH_TOLERANCE_M, CollisionModel, ready_pose_rad
from rx90tui.arm.model import ArmModel
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import JointLimits, OnlineGenerator, plan_joint_move
from rx90tui.config import parse_config
from rx90tui.scene.settings import SceneSettings, default_scene
from rx90tui.teleop.follow import path_contact


def percentiles(durations_us: list[float]) -> str:
    ordered = sorted(durations_us)

    def at(p: float) -> float:
        return ordered[min(len(ordered) - 1, int(p * len(ordered)))]

    return (
        f"mean {statistics.fmean(ordered):7.1f}  median {at(0.5):7.1f}  "
        f"p99 {at(0.99):7.1f}  max {ordered[-1]:8.1f} µs"
    )


def timed(calls: list[Callable[[], object]]) -> list[float]:
    out = []
    for call in calls:
        start = time.perf_counter_ns()
        call()
        out.append((time.perf_counter_ns() - start) / 1000.0)
    return out


def crowded_scene(model: ArmModel, rng: np.random.Generator) -> SceneSettings:
    """The table and 19 more obstacles around the arm, none overlapping it at READY."""
    table = default_scene(-0.35)[0]
    boxes = [table.to_mapping()]
    cylinders: list[dict] = []
    planes = [{"name": "wall", "center_m": [-0.9, 0.0, 0.0], "rpy_deg": [0, 90, 0]}]
    ready = ready_pose_rad(model.settings)
    while len(boxes) + len(cylinders) + len(planes) < 20:
        angle = rng.uniform(-math.pi, math.pi)
        radius = rng.uniform(0.45, 1.1)
        centre = [radius * math.cos(angle), radius * math.sin(angle), rng.uniform(-0.3, 0.8)]
        kind = "box" if rng.random() < 0.6 else "cylinder"
        name = f"{kind}{len(boxes) + len(cylinders)}"
        if kind == "box":
            entry = {
                "name": name,
                "size_m": rng.uniform(0.05, 0.25, 3).tolist(),
                "center_m": centre,
                "rpy_deg": rng.uniform(-180, 180, 3).tolist(),
            }
        else:
            entry = {
                "name": name,
                "radius_m": float(rng.uniform(0.02, 0.1)),
                "length_m": float(rng.uniform(0.1, 0.6)),
                "center_m": centre,
                "rpy_deg": rng.uniform(-180, 180, 3).tolist(),
            }
        trial = SceneSettings.from_mapping(
            {"box": boxes + ([entry] if kind == "box" else []),
             "cylinder": cylinders + ([entry] if kind == "cylinder" else []),
             "plane": planes}
        )  # fmt: skip
        if CollisionModel(model, trial).proximity(ready).distance_m > 0.05:
            (boxes if kind == "box" else cylinders).append(entry)
    return SceneSettings.from_mapping({"box": boxes, "cylinder": cylinders, "plane": planes})


async def pipeline_cost(
    seconds: float, gap_s: float = 0.0, exact: bool = False
) -> tuple[list[float], list[float]]:
    """Thread CPU (µs) of each ``on_sample`` (after the first half second), and of the ones
    while the hand moves, with the default scene's checks on; see the module docstring.

    ``gap_s``: real seconds slept before each sample (0: back to back). ``exact``: the follow
    step without its bounds (``FollowRules.bounds`` False): every sample decomposes the
    Jacobian at its target, computes the flange's at the arm for its stopping distance and
    the flange at its path's start, the follow step before its shortcuts.
    """
    from rx90tui import gcpolicy
    from rx90tui.arm.motion import MotionController
    from rx90tui.clock import SimulatedClock
    from rx90tui.core.events import EventBus
    from rx90tui.core.state import DaemonState
    from rx90tui.protocols.p1_site import PoseSample
    from rx90tui.robots.sim import SimulatedArm
    from rx90tui.teleop.pipeline import Teleoperation
    from rx90tui.teleop.settings import TeleopSettings

    clock = SimulatedClock()
    state = DaemonState(EventBus(clock))
    arm = ArmSettings(start_pose_deg=(0.0, 0.0, 0.0, 0.0, 90.0, 0.0))  # bench/latency.py's
    model = ArmModel(arm)
    robot = SimulatedArm(arm, clock)
    await robot.connect()
    collision = CollisionModel(model, parse_config({}).scene)
    motion = MotionController(arm, model, robot, clock, collision=collision)
    teleop = Teleoperation(
        state=state, motion=motion, model=model, settings=TeleopSettings(), clock=clock
    )
    if exact:
        teleop._rules = dataclasses.replace(teleop._rules, bounds=False)
    state.set_params({"SiteM": 0}, "bench")
    gcpolicy.install()  # as the daemon runs (full collections only at rest)
    tasks = [asyncio.ensure_future(motion.run()), asyncio.ensure_future(teleop.run())]
    teleop.on_connection(0, True)
    every: list[float] = []
    moving: list[float] = []
    base = 0.0
    try:
        for i in range(round(seconds * 100)):
            t = i * 0.01
            phase = t % 1.0
            if phase < 0.4:
                y = base + 0.005 * math.sin(2.0 * math.pi * phase / 0.4)
            else:
                if abs(phase - 0.75) < 0.005:
                    base = 0.01 - base
                y = base
            await clock.advance(0.01)
            sample = PoseSample(t, 0.0, y, 0.0, 0.0, 0.0, 0.0)
            if gap_s:
                time.sleep(gap_s)
            start = time.thread_time_ns()
            teleop.on_sample(0, sample, clock.now())
            spent = (time.thread_time_ns() - start) / 1000.0
            if t >= 0.5:
                every.append(spent)
                if phase < 0.4:
                    moving.append(spent)
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        gcpolicy.uninstall()
    assert teleop.errors == 0 and motion.safety_violations == 0
    return every, moving


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000, help="configurations / poses")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--block", type=int, default=100, help="IK poses per turn")
    parser.add_argument("--repeat", type=int, default=3, help="IK solves per pose (least kept)")
    parser.add_argument(
        "--pipeline-s", type=float, default=10.0, help="simulated seconds of teleoperation"
    )
    parser.add_argument(
        "--gap-run-s", type=float, default=4.0, help="simulated seconds of each gap run"
    )
    parser.add_argument("--rounds", type=int, default=2, help="alternated rounds of gap runs")
    args = parser.parse_args(argv)
    if args.n <= 0 or args.block <= 0 or args.repeat <= 0 or args.rounds <= 0:
        parser.error("--n, --block and --repeat must be positive")
    rng = np.random.default_rng(args.seed)
    settings = ArmSettings()
    model = ArmModel(settings)
    limits = JointLimits.from_settings(settings)
    q_random = [rng.uniform(model.q_min_rad, model.q_max_rad) for _ in range(args.n)]

    print(f"{args.n} random configurations within the joint ranges (seed {args.seed})\n")
    default = CollisionModel(model, parse_config({}).scene)
    crowded = CollisionModel(model, crowded_scene(model, rng))
    for label, collision in (("default scene (table)", default), ("20 obstacles", crowded)):
        times = timed([lambda q=q, c=collision: c.proximity(q) for q in q_random])
        print(f"per-cycle query, {label:<22} {collision.pair_count:3d} pairs: {percentiles(times)}")

    # Teleoperation's per-sample collision work: proximity now, at the target, path check.
    gen = OnlineGenerator(limits, settings.control_period_s)
    q = settings.start_pose_rad.copy()
    gen.reset(q, np.zeros(6), np.zeros(6))
    per_sample: list[float] = []
    checked: list[int] = []
    for k in range(min(args.n, 1000)):
        target = settings.start_pose_rad + 0.15 * math.sin(2 * math.pi * k / 400.0)
        start = time.perf_counter_ns()
        q_now = gen.state()[0]
        now = default.proximity(q_now)
        default.proximity(target)
        path = gen.preview(target, np.zeros(6, dtype=bool))
        path_contact(default, path, now)  # the sweep bound first, then sampling if needed
        per_sample.append((time.perf_counter_ns() - start) / 1000.0)
        extent = path.extent_rad()
        floor = min(default.stop_m, now.distance_m - PATH_TOLERANCE_M)
        cleared = now.distance_m - 2.0 * default.sweep_bound_m(extent) >= floor
        checked.append(0 if cleared else 1 + int(not default.pairs_clear(q_now, extent, floor)))
        gen.set_target(target)
        for _ in range(2):  # 100 Hz samples, 250 Hz cycles
            gen.step()
    print(
        f"teleoperation, collision work per sample (default scene): {percentiles(per_sample)}"
        f"  (of {len(checked)} paths, {checked.count(1)} cleared pair by pair, "
        f"{checked.count(2)} sampled; the rest by the one bound)"
    )

    every, moving = asyncio.run(pipeline_cost(args.pipeline_s))
    print(f"teleoperation, on_sample CPU, every sample:  {percentiles(every)}")
    print(f"teleoperation, on_sample CPU, hand moving:   {percentiles(moving)}")
    # The same moving samples 10 ms of real time apart, as a 100 Hz tracker's reach the
    # daemon, with the follow step's bounds and without them (the baseline), alternated.
    runs: dict[tuple[float, bool], list[float]] = {}
    for _ in range(args.rounds):
        for gap in (0.0, 0.01):
            for exact in (True, False):
                _, moving = asyncio.run(pipeline_cost(args.gap_run_s, gap, exact))
                runs.setdefault((gap, exact), []).extend(moving)
    for gap in (0.0, 0.01):
        label = "back to back" if gap == 0.0 else "10 ms apart "
        exact_p50 = statistics.median(runs[(gap, True)])
        bounded_p50 = statistics.median(runs[(gap, False)])
        print(
            f"teleoperation, hand moving, {label}, exact:   {percentiles(runs[(gap, True)])}\n"
            f"teleoperation, hand moving, {label}, bounds:  {percentiles(runs[(gap, False)])}"
            f"  (p50 {bounded_p50 / exact_p50:.2f}x the exact)"
        )

    # A typical move order and a straight line, default scene.
    q0 = settings.start_pose_rad
    q1 = q0 + np.radians([90.0, 10.0, -20.0, 30.0, -20.0, 45.0])
    move = plan_joint_move(q0, np.zeros(6), np.zeros(6), q1, 1.5, limits)
    line_target = model.fk(q0)
    line_target = type(line_target)(line_target.position_m - [0.3, 0.2, 0.3], line_target.rotation)
    line = plan_cartesian_move(model, q0, line_target, 1.0, limits, ik.solve_nearest)
    for label, plan in (("joint move, 1.5 s", move), ("straight line, 0.3 m", line)):
        samples_n = [0]

        def check(plan=plan, samples_n=samples_n) -> None:
            contact, samples_n[0] = default.check_path(plan.at, plan.duration)
            assert contact is None

        times = timed([check] * 50)
        print(
            f"path check of a {label:<20}: {percentiles(times)}  "
            f"({samples_n[0]} configurations, {plan.duration:.2f} s)"
        )

    # Closed-form IK vs DLS, same poses, interleaved.
    poses = []
    for q in q_random:
        if abs(model.to_model(q)[4]) < math.radians(settings.wrist_singular_deg):
            continue
        if model.condition_number(q) >= settings.singular_halt_cond:
            continue
        poses.append(model.fk(q))
    closed_us: list[float] = []
    dls_us: list[float] = []
    unverified_us: list[float] = []  # the closed form without its FK check, for its cost
    failures = {"closed": 0, "dls": 0, "unverified": 0}
    worst = 0.0
    for first in range(0, len(poses), args.block):
        block = poses[first : first + args.block]
        for name, out in (
            ("closed", closed_us),
            ("dls", dls_us),
            ("unverified", unverified_us),
        ):
            for pose in block:
                least = math.inf
                for _ in range(args.repeat):
                    start = time.perf_counter_ns()
                    try:
                        if name == "closed":
                            solution = ik.solve_nearest(model, pose, q0, check_singular=False)
                        elif name == "dls":
                            solution = ik.solve_dls(model, pose, q0)
                        else:
                            solution = ik.solve_nearest(
                                model, pose, q0, check_singular=False, verify=False
                            )
                    except ik.IKError:
                        solution = None
                    least = min(least, (time.perf_counter_ns() - start) / 1000.0)
                failures[name] += solution is None
                out.append(least)
                if name == "closed" and solution is not None:
                    worst = max(worst, ik.pose_errors(model, solution, pose)[0])
    print(
        f"\nIK on {len(poses)} reachable poses, from the start pose "
        f"(per pose the least of {args.repeat} solves):"
    )
    print(f"  closed form, nearest, verified by FK: {percentiles(closed_us)}")
    print(f"  damped least squares (baseline):      {percentiles(dls_us)}")
    print(f"  closed form without the FK check:     {percentiles(unverified_us)}")
    print(
        f"  speed-up: {statistics.fmean(dls_us) / statistics.fmean(closed_us):.1f}x (mean), "
        f"{statistics.median(dls_us) / statistics.median(closed_us):.1f}x (median); "
        f"failures: closed {failures['closed']}, DLS {failures['dls']}; "
        f"worst closed-form FK position error {worst:.1e} m"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
