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
  ``do move`` pairs a second, each followed by the arm's stop (they do not blend);
- **STOP → Ctrl-C** (issue 17): a daemon in this process drives the emulator; while a move
  order runs (``do move`` blocks until the motion is done), a stop is given three ways — the
  console's key (``Daemon.operator_stop`` handed to the daemon's loop from another thread, as
  the console does), the legacy IHM clutch (a ``10`` line with ``Susp`` = 1 over TCP) and a
  latched hold (``robot_link``-style, set on the loop) — and the time from the stop to the
  ``\x03`` byte arriving at the emulator is taken, p50/p99 ms (goal p99 ≤ 50 ms); then the
  console's own two ways at 38400: ``DaemonBridge.operator_stop`` (a console in the daemon's
  process, ``--same-process``) and ``RemoteBridge.operator_stop`` on a socket pair the
  control server adopted (the console of ``rx90tui``, a process of its own: here a thread of
  this one, so the figure is the extra hop, not the child's scheduling);
- **a 5 s move**: a joint move order whose J1 travel takes about 5 s at the monitor speed:
  the reply deadline the backend gives it, and the controller's real duration (prompt minus
  send) against the emulator's own motion time.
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


async def _daemon(baud: int):
    from rx90tui.config import parse_config
    from rx90tui.daemon import Daemon

    emu = VPlusEmulator(baud=baud, powered=True, calibrated=True, power_press_s=0.0).start()
    config = parse_config(
        {
            "platforms": {"ihm": {"port": 0}, "dreams": {"port": 0}},
            "params": {"SiteM": 3, "RobotRX90": 1},
            "robot": {
                "backend": "vplus",
                "device": emu.path,
                "baud": baud,
                "poll_period_s": 0.5,
                "speed_percent": 10.0,
            },
            "arm": {"max_move_duration_s": 60.0},
        }
    )
    d = Daemon(config)
    await d.start()
    d.state.set_params({"RobotRX90": 1}, "bench")
    await _until(lambda: d.state["RX90_Stat"] == 1, 30.0)
    return emu, d


async def _until(predicate, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise RuntimeError("the emulated cell did not get there in time")
        await asyncio.sleep(0.002)


def _ihm_susp_line(d, susp: int) -> bytes:
    from rx90tui.protocols.ihm_param import PARAM_NAMES
    from rx90tui.protocols.p3_ihm import SetParams, format_ihm_line

    params = d.state.params()
    values = tuple(susp if n == "Susp" else params[n] for n in PARAM_NAMES)
    return format_ihm_line(SetParams(values)).encode("ascii")


async def stop_latency(baud: int, n: int) -> dict[str, list[float]]:
    """Per way of stopping, the stop → Ctrl-C-at-the-controller times (s)."""
    import threading

    from rx90tui.protocols.p3_ihm import MOVE_JOINTS, MoveOrder

    emu, d = await _daemon(baud)
    reader, writer = await asyncio.open_connection("127.0.0.1", d.ihm_listener.port)
    out: dict[str, list[float]] = {"console key": [], "IHM clutch": [], "latched hold": []}
    try:
        for i in range(n):
            for way in out:
                q = d.motion.measured.q.copy()
                q[0] += np.radians(60.0 if i % 2 == 0 else -60.0)
                d.handle_move_order(MoveOrder(MOVE_JOINTS, tuple(q), 1.0), "bench")
                await _until(lambda: emu.moving, 10.0)
                await asyncio.sleep(0.05)
                seen = emu.interrupts
                if way == "console key":
                    t0 = time.monotonic()
                    threading.Thread(target=d.call_soon, args=(d.operator_stop, "bench")).start()
                elif way == "IHM clutch":
                    line = _ihm_susp_line(d, 1)
                    t0 = time.monotonic()
                    writer.write(line)
                    await writer.drain()
                else:
                    t0 = time.monotonic()
                    d.state.add_hold("bench", "latched", "bench: a latched hold")
                await _until(lambda seen=seen: emu.interrupts > seen, 10.0)
                out[way].append(emu.interrupt_times[-1] - t0)
                await _until(lambda: d.motion.mode.value == "hold", 10.0)
                if way == "IHM clutch":
                    writer.write(_ihm_susp_line(d, 0))
                    await writer.drain()
                    await _until(lambda: d.state["Susp"] == 0, 5.0)
                d.clear_holds("bench")
                await _until(lambda: not d.state.latched, 5.0)
    finally:
        writer.close()
        await d.stop("bench over")
        emu.stop()
    return out


def console_stop_latency(baud: int, n: int) -> dict[str, list[float]]:
    """STOP → Ctrl-C from a console's own bridge: in the daemon's process, and over the
    socket pair of ``rx90tui``'s console process (s)."""
    import socket
    import tempfile

    from rx90tui.config import parse_config
    from rx90tui.console.bridge import DaemonBridge
    from rx90tui.console.remote import RemoteBridge
    from rx90tui.protocols.p3_ihm import MOVE_JOINTS, MoveOrder

    def until(predicate, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise RuntimeError("the emulated cell did not get there in time")
            time.sleep(0.002)

    emu = VPlusEmulator(baud=baud, powered=True, calibrated=True, power_press_s=0.0).start()
    config = parse_config(
        {
            "platforms": {"ihm": {"port": 0}, "dreams": {"port": 0}},
            "params": {"SiteM": 3},
            "robot": {"backend": "vplus", "device": emu.path, "baud": baud, "speed_percent": 10.0},
            "arm": {"max_move_duration_s": 60.0},
            "control": {"socket": f"{tempfile.mkdtemp(prefix='rx90-bench-')}/control.sock"},
        }
    )
    host = DaemonBridge(config)
    host.start()
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    host.submit(host.session.control.adopt, ours).result(5)
    remote = RemoteBridge(config, "", fd=theirs.detach())
    remote.start()
    out: dict[str, list[float]] = {"same process": [], "own process": []}
    try:
        d = host.daemon
        host.set_param("RobotRX90", 1).result(5)
        until(lambda: d.state["RX90_Stat"] == 1, 30.0)
        for i in range(n):
            for way, bridge in (("same process", host), ("own process", remote)):
                q = d.motion.measured.q.copy()
                q[0] += np.radians(60.0 if i % 2 == 0 else -60.0)
                host.move(MoveOrder(MOVE_JOINTS, tuple(q), 1.0)).result(5)
                until(lambda: emu.moving, 10.0)
                time.sleep(0.05)
                seen = emu.interrupts
                t0 = time.monotonic()
                bridge.operator_stop()
                until(lambda seen=seen: emu.interrupts > seen, 10.0)
                out[way].append(emu.interrupt_times[-1] - t0)
                until(lambda: d.motion.mode.value == "hold", 10.0)
                host.clear_holds().result(5)
                until(lambda: not d.state.latched, 5.0)
    finally:
        remote.stop("bench over")
        host.stop("bench over")
        emu.stop()
    return out


async def five_second_move(baud: int) -> tuple[float, float, float]:
    """(reply deadline, the controller's duration as reported, the emulator's motion) s."""
    from rx90tui.core.events import MoveReported
    from rx90tui.protocols.p3_ihm import MOVE_JOINTS, MoveOrder

    emu, d = await _daemon(baud)
    ended: list[MoveReported] = []
    d.bus.subscribe(lambda e: ended.append(e.payload), {MoveReported})
    try:
        speed = np.radians(ARM.vmax_deg_s[0]) * 0.10  # J1 at the monitor speed (10 %)
        travel = 5.0 * speed / (np.pi / 2)  # the emulator's smooth profile: peak π/2 × mean
        q = d.motion.measured.q.copy()
        q[0] += travel
        d.handle_move_order(MoveOrder(MOVE_JOINTS, tuple(q), 1.0), "bench")
        await _until(lambda: any(e.outcome == "finished" for e in ended), 60.0)
        done = next(e for e in ended if e.outcome == "finished")
        _, deadline, _ = d.robot.move_log[-1]
        _, t0, t1 = emu.move_log[-1]
        return deadline, float(done.duration_s), t1 - t0
    finally:
        await d.stop("bench over")
        emu.stop()


async def stops_and_moves(n: int) -> None:
    print(f"\n{'baud':>6} {'way':>13} {'STOP → Ctrl-C p50/p99/max ms':>30}")
    for baud in (9600, 38400):
        got = await stop_latency(baud, n)
        for way, values in got.items():
            print(
                f"{baud:>6} {way:>13} {pct(values, 50) * 1e3:>10.1f} / "
                f"{pct(values, 99) * 1e3:.1f} / {max(values) * 1e3:.1f}  (n={len(values)})"
            )
    for way, values in console_stop_latency(38400, n).items():
        print(
            f"{38400:>6} {'console, ' + way:>13} {pct(values, 50) * 1e3:>10.1f} / "
            f"{pct(values, 99) * 1e3:.1f} / {max(values) * 1e3:.1f}  (n={len(values)})"
        )
    print(f"\n{'baud':>6} {'5 s move: deadline s':>22} {'reported s':>11} {'emulator s':>11}")
    for baud in (9600, 38400):
        deadline, reported, actual = await five_second_move(baud)
        print(f"{baud:>6} {deadline:>22.2f} {reported:>11.3f} {actual:>11.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="streaming run per baud rate")
    parser.add_argument("--stops", type=int, default=20, help="stops per way and baud rate")
    parser.add_argument(
        "--only-stops", action="store_true", help="only the STOP and 5 s move phases"
    )
    args = parser.parse_args()
    if not args.only_stops:
        asyncio.run(bench(args.seconds))
    asyncio.run(stops_and_moves(args.stops))


if __name__ == "__main__":
    main()
