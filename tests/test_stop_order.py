"""Issue 9 item 1: every stop brakes the arm to rest and nothing restarts it meanwhile.

The stop order (``rx90tui/runtime.py``): a hold nothing can clear and a lock-out first, then
the sources stop, then the arm brakes to rest within its limits, then the drive is let go.
Before, ``Daemon.stop()`` only called ``motion.stop()`` while teleoperation and the site client
ran on, so the arm went back to following the tracker for 5 s (14° and 33° excursions).

A stop that brakes is seen in the commanded joints: from the stop on, no joint's speed changes
sign (a new target would turn it round: the hand oscillates), the arm is at rest within its
braking time, and it moves at most its braking distance.
"""

from __future__ import annotations

import asyncio
import math
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from rx90tui.arm.motion import Mode
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import braking_distance
from rx90tui.clock import SimulatedClock
from rx90tui.config import parse_config
from rx90tui.core.events import HoldChanged, JointsSampled
from rx90tui.core.holds import SHUTDOWN
from rx90tui.daemon import Daemon
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.record.format import read_session
from rx90tui.runtime import Session
from tests.conftest import free_port, make_config, stop_daemon
from tests.procs import Program, ports_config, rx90tui

ARM = ArmSettings()
#: The longest braking from full speed (s): per joint vmax/amax plus the jerk ramps.
BRAKING_BOUND_S = float(
    np.max(ARM.vmax_rad_s / ARM.amax_rad_s2 + 2.0 * ARM.amax_rad_s2 / ARM.jmax_rad_s3)
)
#: The farthest a joint travels while braking from full speed (rad).
#: A stop (SIGTERM, the console's quit) is done within this, on the daemon's clock (s).
STOP_WITHIN_S = 3.0
BRAKING_DISTANCE_RAD = braking_distance(ARM.vmax_rad_s, ARM.amax_rad_s2, ARM.jmax_rad_s3)


def assert_braked_to_rest(times_s: list[float], q_rad: list[np.ndarray], t_stop: float) -> None:
    """Joints sampled from ``t_stop`` until the arm came to rest (the daemon lets go and ends
    its control loop then): no speed turns round, the samples end within the braking time,
    and no joint went beyond its braking distance."""
    assert len(q_rad) >= 3, "too few samples after the stop"
    q = np.array(q_rad)
    v = np.diff(q, axis=0) / np.diff(np.array(times_s))[:, None]
    for j in range(q.shape[1]):
        moving = v[np.abs(v[:, j]) > 1e-6, j]
        assert np.all(moving > 0) or np.all(moving < 0), f"J{j + 1} turned round after the stop"
    moved = np.flatnonzero(np.abs(np.diff(q, axis=0)).max(axis=1) > 1e-12)
    took = (times_s[int(moved[-1]) + 1] if moved.size else t_stop) - t_stop
    assert took <= BRAKING_BOUND_S + 0.05, (
        f"moving {took:.3f} s after the stop (braking bound {BRAKING_BOUND_S:.3f} s)"
    )
    assert np.all(np.abs(q[-1] - q[0]) <= BRAKING_DISTANCE_RAD + 1e-9), "moved past braking"


def assert_at_rest(d: Daemon) -> None:
    c = d.motion.commanded
    assert d.motion.mode is Mode.HOLD and not c.v.any() and not c.a.any()


# -- through the real program: SIGTERM while the arm follows the tracker ---------------------
def test_sigterm_while_following_brakes_to_rest_and_exits(tmp_path: Path) -> None:
    """The issue's reproduction: ``site-sim opto`` + ``daemon --record``, SIGTERM while
    teleoperation is engaged. How soon the stop is done is checked on the simulated clock
    (:func:`test_session_stop_brakes_while_the_tracker_goes_on`): a machine under load makes
    the program's exit slow, not wrong."""
    ports = {name: free_port() for name in ("ihm", "dreams", "opto")}
    cfg = ports_config(tmp_path / "cell.toml", ports, "[params]\nSiteM = 0\nRobotRX90 = 1\n")
    record = tmp_path / "s.jsonl"
    site = Program("site-sim", "opto", "--port", str(ports["opto"]))
    daemon = Program("daemon", "--config", str(cfg), "--record", str(record))
    try:
        site.wait_line("simulated master site")
        daemon.wait_line("teleoperation engaged")
        # moving, as far as the recording (flushed every 100 ms) shows
        deadline = time.monotonic() + 20
        while not _moving(record):
            assert time.monotonic() < deadline, "the arm never moved"
            time.sleep(0.05)
        daemon.signal(signal.SIGTERM)
        assert daemon.wait(30) == 0  # generous: see the docstring
    finally:
        daemon.stop()
        site.stop()
    assert "Traceback" not in daemon.text and "daemon stopped" in daemon.text
    assert "was not at rest" not in daemon.text  # the daemon let go only at rest
    session = read_session(record)
    t_stop = next(
        e.t
        for e in session.events
        if isinstance(e.payload, HoldChanged) and e.payload.name == SHUTDOWN and e.payload.active
    )
    joints = [
        e.payload for e in session.events if isinstance(e.payload, JointsSampled) and e.t >= t_stop
    ]
    assert_braked_to_rest(
        [j.tick_t_s for j in joints], [np.array(j.commanded_rad) for j in joints], t_stop
    )


def _moving(record: Path) -> bool:
    if not record.exists():
        return False
    joints = [
        e.payload for e in read_session(record).events if isinstance(e.payload, JointsSampled)
    ]
    if len(joints) < 2:
        return False
    a, b = joints[-2], joints[-1]
    speed = np.abs(np.subtract(b.commanded_rad, a.commanded_rad)) / (b.tick_t_s - a.tick_t_s)
    return bool(np.max(speed) > 0.05)


# -- in-process, on the simulated clock: every other stop path --------------------------------
class Cell:
    """A daemon on the simulated clock, following a hand that oscillates (a new target every
    sample would turn the arm round), with every control cycle's setpoint kept."""

    def __init__(self, daemon: Daemon, clock: SimulatedClock) -> None:
        self.d, self.clock = daemon, clock
        self.t_hand = 0.0
        self.cycles: list[tuple[float, np.ndarray, np.ndarray]] = []  # t, commanded, measured
        daemon.motion.subscribe(lambda c, m: self.cycles.append((c.t, c.q.copy(), m.q.copy())))

    async def follow(self, seconds: float) -> None:
        for _ in range(round(seconds * 100)):
            self.t_hand += 0.01
            x = 0.06 * math.sin(2.0 * math.pi * self.t_hand / 1.5)
            self.d.handle_sample(0, PoseSample(self.t_hand, x, 0.0, 0.0, 0.0, 0.0, 0.0), "")
            await self.clock.advance(0.01)

    async def engage(self) -> None:
        await self.clock.advance(0.05)
        await self.follow(1.0)
        assert self.d.teleop.engaged and np.max(np.abs(self.d.motion.commanded.v)) > 0.05

    def since(self, t: float, *, measured: bool = False) -> tuple[list[float], list[np.ndarray]]:
        """Setpoints (or the arm's measured joints) from ``t`` on."""
        kept = [(ct, m if measured else q) for ct, q, m in self.cycles if ct >= t]
        return [ct for ct, _ in kept], [q for _, q in kept]


async def make_cell(**sections) -> Cell:
    clock = SimulatedClock()
    d = Daemon(make_config(params={"SiteM": 0, "RobotRX90": 1}, **sections), clock=clock)
    await d.start()
    cell = Cell(d, clock)
    await cell.engage()
    return cell


async def test_session_stop_brakes_while_the_tracker_goes_on() -> None:
    """The console's quit and the signal handler both call ``Session.request_stop``; the
    stop is done within :data:`STOP_WITHIN_S` of the daemon's (simulated) clock."""
    clock = SimulatedClock()
    session = Session(make_config(params={"SiteM": 0, "RobotRX90": 1}), clock=clock)
    await session.start()
    cell = Cell(session.daemon, clock)
    await cell.engage()
    t_stop = clock.now()
    session.request_stop("console: operator quit")
    stopping = asyncio.ensure_future(session.stop())
    while not stopping.done():  # the tracker goes on streaming: nothing may follow it
        assert clock.now() - t_stop < STOP_WITHIN_S, f"not stopped within {STOP_WITHIN_S} s"
        await cell.follow(0.01)
    await cell.follow(0.5)
    stopping.result()
    assert session.daemon.motion.lockout is not None
    assert_braked_to_rest(*cell.since(t_stop), t_stop)
    assert_at_rest(session.daemon)
    assert not session.daemon.motion.drive_enabled  # let go only once at rest


async def test_the_shutdown_hold_cannot_be_cleared_and_move_orders_are_refused() -> None:
    cell = await make_cell()
    d = cell.d
    d.begin_stop("test")
    assert d.clear_holds("console") == []  # the operator's clear lifts nothing
    assert d.state.holds.get(SHUTDOWN) is not None
    assert "stopping" in (d.move_refusal() or "")
    d.state.set_params({"SiteM": 3}, "test")  # even with the IHM as master site
    assert "stopping" in (d.move_refusal() or "")
    await stop_daemon(d)


async def test_robot_released_while_following_brakes_before_letting_go() -> None:
    """``RobotRX90`` 1 → 0 while teleoperation streams: brake to rest, then let go."""
    cell = await make_cell()
    d = cell.d
    t_stop = cell.clock.now()
    d.state.set_params({"RobotRX90": 0}, "test")
    await cell.follow(2.0)
    try:
        # what the arm did (once let go, teleoperation computes again and nothing is sent)
        assert_braked_to_rest(*cell.since(t_stop, measured=True), t_stop)
        assert not d.motion.drive_enabled and d.motion.lockout is None  # released, unlocked
    finally:
        await stop_daemon(d)


async def test_a_fatal_error_stops_the_session_in_the_same_order() -> None:
    """A daemon task that dies (a bug) is fatal: hold, lock-out, brake, let go."""
    clock = SimulatedClock()
    session = Session(make_config(params={"SiteM": 0, "RobotRX90": 1}), clock=clock)
    daemon = session.daemon
    real_loop = daemon._telemetry_loop
    failing = asyncio.Event()

    async def telemetry_then_bug() -> None:
        task = asyncio.ensure_future(real_loop())
        await failing.wait()
        task.cancel()
        raise RuntimeError("injected bug")

    daemon._telemetry_loop = telemetry_then_bug  # type: ignore[method-assign]
    await session.start()
    cell = Cell(daemon, clock)
    await cell.engage()
    waiting = asyncio.ensure_future(session.wait())
    t_stop = clock.now()
    failing.set()
    await cell.follow(0.05)
    assert daemon.failed.is_set() and daemon.stopping
    reason = await asyncio.wait_for(waiting, 5)
    assert reason.startswith("fatal error") and "injected bug" in reason
    stopping = asyncio.ensure_future(session.stop())
    await cell.follow(2.0)
    await asyncio.wait_for(stopping, 10)
    assert_braked_to_rest(*cell.since(t_stop), t_stop)
    assert_at_rest(daemon)


async def test_terminal_lost_is_a_latched_hold_taken_by_the_daemon() -> None:
    cell = await make_cell()
    d = cell.d
    t_stop = cell.clock.now()
    d.terminal_lost("SIGHUP")
    await cell.follow(2.0)
    try:
        assert d.state.holds.get("terminal_lost") is not None
        assert d.motion.mode is Mode.HOLD and not d.teleop.engaged
        assert_braked_to_rest(*cell.since(t_stop), t_stop)
    finally:
        await stop_daemon(d)


def test_a_daemon_that_cannot_start_says_so_and_exits_1(tmp_path: Path) -> None:
    busy = free_port()
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", busy))
        s.listen()
        cfg = ports_config(tmp_path / "busy.toml", {"ihm": busy, "dreams": free_port()})
        done = rx90tui("daemon", "--config", str(cfg), timeout=30)
    assert done.returncode == 1 and "cannot start" in done.stderr
    assert "Traceback" not in done.stderr


# -- the console's quit and hang-up: the bridge hosting the daemon on its own thread ------------
@pytest.mark.parametrize("hang_up", [False, True], ids=["quit", "hang-up"])
def test_the_console_closing_while_following_brakes_to_rest(tmp_path: Path, hang_up) -> None:
    """The console's quit (``bridge.stop``) and its hang-up (``terminal_lost`` then
    ``bridge.stop``) with the arm following the demo's simulated Optotrak."""
    from rx90tui.console.bridge import DaemonBridge

    ports = {name: free_port() for name in ("ihm", "dreams", "opto", "fob", "souris")}
    config = parse_config(
        {"platforms": {n: {"port": p} for n, p in ports.items()}, "igrip": {"port": free_port()}}
    )
    record = tmp_path / "console.jsonl"
    bridge = DaemonBridge(config, demo=True, record=str(record), switch_interval_s=None)
    bridge.start()
    try:
        deadline = time.monotonic() + 30
        while not _moving(record):
            assert time.monotonic() < deadline, "the arm never followed the simulated site"
            time.sleep(0.05)
        if hang_up:
            bridge.terminal_lost("SIGHUP")
        bridge.stop("operator quit")
    finally:
        bridge.stop("test over")
    events = read_session(record).events
    first_hold = next(
        e.t
        for e in events
        if isinstance(e.payload, HoldChanged)
        and e.payload.active
        and e.payload.name in (SHUTDOWN, "terminal_lost")
    )
    joints = [
        e.payload for e in events if isinstance(e.payload, JointsSampled) and e.t >= first_hold
    ]
    assert_braked_to_rest(
        [j.tick_t_s for j in joints], [np.array(j.commanded_rad) for j in joints], first_hold
    )
