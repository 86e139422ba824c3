"""Benchmark: the V+ serial link (issue 12) over the pty emulator, at 9600 and 38400 baud.

Run from the repository root:  PYTHONPATH=. python bench/vplus.py [--seconds 8]

The emulator (:class:`rx90tui.sim.vplus_sim.VPlusEmulator`) spends ten bit times per byte
each way, as an 8N1 line does, in one thread (half duplex: the worst case; the real RS-232
line is full duplex). Reported per baud rate:

- ``where`` round trip: the command sent → its two blocks parsed (monitor mode), p50/p99 ms;
- the streaming program (``[robot] teleop = "stream"``): sustained setpoints/s while a 250 Hz
  control loop feeds a 1°/s ramp, against the budget :func:`stream_period_s` allows, and the
  latency setpoint → its measured joints (the moment the control loop hands the setpoint to
  the backend until the program's ``J`` reply to it is parsed), p50/p99 ms;
- monitor moves (``[robot] teleop = "moves"``, ``stream_period_s`` 0): sustained ``do set`` +
  ``do move`` pairs a second, each followed by the arm's stop (they do not blend).
"""

from __future__ import annotations

import argparse
import asyncio
import time

import numpy as np

from rx90tui.arm.model import ArmModel
from rx90tui.arm.robot import JointState
from rx90tui.arm.settings import ArmSettings
from rx90tui.clock import MonotonicClock
from rx90tui.robots.settings import RobotSettings
from rx90tui.robots.vplus import VPlusRobot
from rx90tui.robots.vplus_protocol import stream_period_s
from rx90tui.sim.vplus_sim import VPlusEmulator

ARM = ArmSettings()
CYCLE_S = 0.004  # the daemon's control period (250 Hz)


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


async def robot_on(baud: int, teleop: str) -> tuple[VPlusEmulator, VPlusRobot]:
    emu = VPlusEmulator(baud=baud, powered=True, calibrated=True, power_press_s=0.0).start()
    settings = RobotSettings(
        backend="vplus",
        device=emu.path,
        baud=baud,
        teleop=teleop,
        poll_period_s=5.0,  # polls out of the way: the streamed replies measure
        stream_period_s=0.0,
        command_timeout_s=5.0,
        speed_percent=50.0,
    )
    robot = VPlusRobot(settings, ARM, ArmModel(ARM), MonotonicClock())
    await robot.connect()
    return emu, robot


async def where_round_trip(baud: int, n: int) -> list[float]:
    emu, robot = await robot_on(baud, "moves")
    await robot._stop_task()  # the link alone: no drive task polling beside us
    link = robot._link
    assert link is not None
    times = []
    try:
        for _ in range(n):
            t0 = time.perf_counter()
            await link.run("where", timeout_s=5.0)
            times.append(time.perf_counter() - t0)
    finally:
        await robot.disconnect()
        emu.stop()
    return times


async def feed(robot: VPlusRobot, seconds: float) -> tuple[float, list[float]]:
    """A slow ramp on J1 at 250 Hz; returns (sent per second, latencies s)."""
    start = robot.measured().q.copy()
    given: dict[tuple[float, ...], float] = {}  # setpoint as sent (degrees) → time handed over
    latencies: list[float] = []
    seen = robot.setpoints_streamed
    n0, t0 = robot.setpoints_streamed + robot.moves_sent, time.perf_counter()
    k = 0
    while time.perf_counter() - t0 < seconds:
        k += 1
        q = start.copy()
        # a ramp of 1°/s on J1: well within VMAX, and a new value (at 0.001°) every cycle
        q[0] += np.radians(1.0) * k * CYCLE_S
        now = robot._clock.now()
        robot.command(JointState(now, q, np.zeros(6), np.zeros(6)))
        given.setdefault(tuple(round(float(v), 3) for v in np.degrees(q)), time.perf_counter())
        await asyncio.sleep(max(0.0, t0 + k * CYCLE_S - time.perf_counter()))
        if robot.setpoints_streamed > seen:
            seen = robot.setpoints_streamed
            _, values = robot.sent_setpoints[-1]
            handed = given.get(tuple(round(v, 3) for v in values))
            if handed is not None:
                latencies.append(time.perf_counter() - handed)
        if len(given) > 5000:
            given.clear()
    sent = robot.setpoints_streamed + robot.moves_sent - n0
    return sent / (time.perf_counter() - t0), latencies


async def bench(seconds: float) -> None:
    print(
        f"{'baud':>6} {'where p50/p99 ms':>18} {'stream /s (budget)':>20} "
        f"{'setpoint→J p50/p99 ms':>22} {'moves /s':>9}"
    )
    for baud in (9600, 38400):
        rt = await where_round_trip(baud, 20)
        emu, robot = await robot_on(baud, "stream")
        try:
            rate, lat = await feed(robot, seconds)
        finally:
            await robot.disconnect()
            emu.stop()
        emu, robot = await robot_on(baud, "moves")
        try:
            moves, _ = await feed(robot, seconds / 2)
        finally:
            await robot.disconnect()
            emu.stop()
        budget = 1.0 / stream_period_s(baud)
        print(
            f"{baud:>6} {pct(rt, 50) * 1e3:>8.0f} / {pct(rt, 99) * 1e3:<7.0f} "
            f"{rate:>10.1f} ({budget:4.1f})    "
            f"{pct(lat, 50) * 1e3:>9.0f} / {pct(lat, 99) * 1e3:<9.0f} {moves:>9.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="streaming run per baud rate")
    args = parser.parse_args()
    asyncio.run(bench(args.seconds))


if __name__ == "__main__":
    main()
