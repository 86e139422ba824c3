"""Teleoperation end to end over real sockets on 127.0.0.1: an in-test P1 site server → the
real Daemon → the simulated arm → DREAMS / IHM / IGRIP clients.

The daemon runs on a SimulatedClock: socket traffic is real and waited for on conditions
(with timeouts), time-dependent behaviour (control loop, telemetry, watchdog, backoff) moves
only when the test advances the clock.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import numpy as np

from rx90tui.arm.model import ArmModel
from rx90tui.clock import SimulatedClock
from rx90tui.config import parse_config
from rx90tui.core.holds import WATCHDOG
from rx90tui.daemon import Daemon
from rx90tui.protocols.p1_site import PoseSample, format_pose_line
from rx90tui.protocols.p2_telemetry import parse_igrip_line, parse_telemetry
from tests import conftest

START_DEG = [0.0, 0.0, 0.0, 0.0, 90.0, 0.0]
RATE_HZ = 100.0


async def until(predicate: Callable[[], bool], timeout_s: float = 5.0) -> None:
    """Wait (real time, for socket traffic) until ``predicate()`` holds."""

    async def poll() -> None:
        while not predicate():
            await asyncio.sleep(0.001)

    await asyncio.wait_for(poll(), timeout_s)


class SiteServer(conftest.SiteServer):
    """A master site that streams the hand positions the test gives, at RATE_HZ site time."""

    def __init__(self) -> None:
        super().__init__()
        self.t = 0.0

    @property
    def accepted(self) -> int:
        return self.connections

    def send(self, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> None:  # type: ignore[override]
        self.t += 1.0 / RATE_HZ
        super().send(format_pose_line(PoseSample(self.t, x, y, z, 0.0, 0.0, 0.0)))


class Lines:
    """A TCP client collecting the lines a server sends."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer
        self.lines: list[str] = []
        self.task = asyncio.ensure_future(self._read())

    @classmethod
    async def connect(cls, port: int) -> Lines:
        return cls(*await asyncio.open_connection("127.0.0.1", port))

    async def _read(self) -> None:
        while line := await self.reader.readline():
            self.lines.append(line.decode("ascii"))

    def close(self) -> None:
        self.task.cancel()
        self.writer.close()


def make_daemon(
    clock: SimulatedClock, sites: dict[str, int], igrip_port: int = 1, **params: float
) -> Daemon:
    platforms = {"ihm": {"port": 0}, "dreams": {"port": 0}}
    platforms.update({name: {"port": port} for name, port in sites.items()})
    cfg = parse_config(
        {
            "platforms": platforms,
            "params": {"SiteM": 0, "DREAMS_Telem": 1, **params},
            "arm": {"start_pose_deg": START_DEG},
            "igrip": {"host": "127.0.0.1", "port": igrip_port},
        }
    )
    return Daemon(cfg, clock=clock)


async def stream(
    clock: SimulatedClock,
    daemon: Daemon,
    site: SiteServer,
    hand: Callable[[float], tuple],
    duration_s: float,
) -> None:
    """Send ``hand(t)`` at RATE_HZ; each line is waited for at the daemon, then time moves."""
    for i in range(round(duration_s * RATE_HZ)):
        expected = daemon.stack.received + 1
        site.send(*hand(i / RATE_HZ))
        await until(lambda n=expected: daemon.stack.received >= n)
        await clock.advance(1.0 / RATE_HZ)


def tool_position(daemon: Daemon, q: np.ndarray | None = None) -> np.ndarray:
    return daemon.model.fk(daemon.motion.measured.q if q is None else q).position_m


async def test_tracker_drives_the_arm_and_dreams_sees_it_move() -> None:
    clock = SimulatedClock()
    site = await SiteServer().start()
    d = make_daemon(clock, {"opto": site.port})
    await d.start()
    try:
        await until(lambda: d.state["Opto_Stat"] == 1)
        dreams = await Lines.connect(d.dreams_listener.port)
        await until(lambda: d.state["DREAMS_Stat"] == 1)
        start = tool_position(d)
        await stream(clock, d, site, lambda t: (0.0, 0.0, 0.0), 0.1)
        assert d.state.teleop.status == "engaged"
        await stream(clock, d, site, lambda t: (0.0, 0.05 * min(1.0, t / 0.5), 0.0), 1.5)
        np.testing.assert_allclose(tool_position(d) - start, [0, 0.05, 0], atol=1e-6)
        await until(lambda: len(dreams.lines) > 50)
        _, q_first = parse_telemetry(d.config.telemetry, dreams.lines[0])
        _, q_last = parse_telemetry(d.config.telemetry, dreams.lines[-1])
        model = ArmModel(d.config.arm)
        np.testing.assert_allclose(model.fk(q_first).position_m, start, atol=1e-5)
        np.testing.assert_allclose(model.fk(q_last).position_m - start, [0, 0.05, 0], atol=1e-5)
        assert d.teleop.counters.streamed > 10
        dreams.close()
    finally:
        await conftest.stop_daemon(d)
        await site.close()


async def test_site_killed_mid_stream_holds_then_reconnection_reengages_without_a_jump() -> None:
    clock = SimulatedClock()
    site = await SiteServer().start()
    d = make_daemon(clock, {"opto": site.port})
    await d.start()
    try:
        await until(lambda: d.state["Opto_Stat"] == 1)
        await stream(clock, d, site, lambda t: (0.0, 0.0, 0.0), 0.1)
        await stream(clock, d, site, lambda t: (0.0, 0.1 * t, 0.0), 0.3)  # moving
        t_kill = clock.now()
        site.drop_clients()
        # the drop is seen at once: held well within the watchdog time
        # (Opto_Stat goes -1 then back to 1 as soon as the client reconnects, so wait on the hold)
        await until(lambda: WATCHDOG in {h.name for h in d.state.holds.active})
        assert clock.now() - t_kill <= d.config.teleop.watchdog_s
        assert await clock.run_until(lambda: d.motion.mode.value == "hold", 1.0)
        rest = tool_position(d)

        # the site client reconnects (backoff on the daemon's clock)
        async def reconnected() -> None:
            while not (site.writers and d.state["Opto_Stat"] == 1):
                await clock.advance(0.05)  # the backoff waits on the daemon's clock...
                await asyncio.sleep(0.001)  # ...the connection on real sockets

        await asyncio.wait_for(reconnected(), 10)
        await stream(clock, d, site, lambda t: (0.0, 0.3, 0.0), 0.3)  # hand elsewhere
        assert d.teleop.engaged and WATCHDOG not in {h.name for h in d.state.holds.active}
        np.testing.assert_allclose(tool_position(d), rest, atol=1e-9)
    finally:
        await conftest.stop_daemon(d)
        await site.close()


async def test_a_silent_site_trips_the_watchdog() -> None:
    clock = SimulatedClock()
    site = await SiteServer().start()
    d = make_daemon(clock, {"opto": site.port})
    await d.start()
    try:
        await until(lambda: d.state["Opto_Stat"] == 1)
        await stream(clock, d, site, lambda t: (0.0, 0.02 * t, 0.0), 0.3)
        t_last = clock.now() - 1.0 / RATE_HZ
        assert await clock.run_until(
            lambda: WATCHDOG in {h.name for h in d.state.holds.active}, 0.5
        )
        assert (
            clock.now() - t_last
            <= d.config.teleop.watchdog_s + d.config.arm.control_period_s + 1e-9
        )
        assert d.state["Opto_Stat"] == 1  # still connected, only silent
    finally:
        await conftest.stop_daemon(d)
        await site.close()


async def test_an_unplugged_tracker_shows_its_age_and_goes_off_after_the_site_timeout(
    caplog,
) -> None:
    """Issue 18 point 14: after the FoB emulator was killed (the connection to its driver
    kept), ``FoB_Stat`` stayed on and the watchdog's reason said "no sample … for 100 ms"
    after 10 s. The view gives the last sample's age, rising; the site's state goes 0 after
    ``[teleop] site_timeout_s`` and back to 1 with the next sample; the reason says the real
    age (the log said the hold once)."""
    import logging

    from rx90tui.core.platforms import age_text

    clock = SimulatedClock()
    site = await SiteServer().start()
    d = make_daemon(clock, {"fob": site.port}, SiteM=1)
    timeout = d.config.teleop.site_timeout_s
    await d.start()
    try:
        await until(lambda: d.state["FoB_Stat"] == 1)
        await stream(clock, d, site, lambda t: (0.0, 0.0, 0.0), 0.3)
        assert d.teleop.engaged and d.view().site_age_s < 0.02
        t_last = clock.now() - 1.0 / RATE_HZ
        with caplog.at_level(logging.INFO):
            await clock.advance(0.5)  # silent: the watchdog holds, the site is still on
            view = d.view()
            assert view.site_age_s == clock.now() - t_last
            assert d.state["FoB_Stat"] == 1 and view.teleop.status == "holding"
            assert f"for {age_text(view.site_age_s)} (watchdog 100 ms)" in view.teleop.detail
            assert await clock.run_until(lambda: d.state["FoB_Stat"] == 0, timeout)
            assert timeout < clock.now() - t_last <= timeout + 0.1 + 1e-9
            await clock.advance(10.0)
            view = d.view()
            assert 10.0 < view.site_age_s == clock.now() - t_last
            said = f"no sample from Flock of Birds for {age_text(view.site_age_s)}"
            assert said in view.teleop.detail and "100 ms" not in view.teleop.detail.split("(")[0]
            watchdog = next(h for h in view.holds if h.name == WATCHDOG)
            assert said in watchdog.reason
            assert d.state["FoB_Stat"] == 0 and d.state.platforms[1].connected
        held = [r.getMessage() for r in caplog.records if "safety watchdog" in r.getMessage()]
        assert len(held) == 1 and "for 10" in held[0], held  # the event, once, at ~100 ms
        off = [r.getMessage() for r in caplog.records if "site timeout" in r.getMessage()]
        assert len(off) == 1 and "FoB_Stat 0" in off[0], off
        # it sends again: on at once, the age fresh, teleoperation engages again
        await stream(clock, d, site, lambda t: (0.0, 0.0, 0.0), 0.3)
        assert d.state["FoB_Stat"] == 1 and d.view().site_age_s < 0.02
        assert d.teleop.engaged
    finally:
        await conftest.stop_daemon(d)
        await site.close()


async def test_sitem_switch_over_the_legacy_port_changes_site_and_reengages() -> None:
    clock = SimulatedClock()
    opto, fob = await SiteServer().start(), await SiteServer().start()
    d = make_daemon(clock, {"opto": opto.port, "fob": fob.port})
    await d.start()
    try:
        await until(lambda: d.state["Opto_Stat"] == 1)
        await stream(clock, d, opto, lambda t: (0.0, 0.0, 0.0), 0.1)
        assert d.teleop.engaged
        ihm_reader, ihm_writer = await asyncio.open_connection("127.0.0.1", d.ihm_listener.port)
        ihm_writer.write(b"10 0 1 1 1 0 0 0 0 0 1 0\n")  # SiteM = 1 (Flock of Birds)
        await until(lambda: d.state["SiteM"] == 1)
        assert not d.teleop.engaged
        await until(lambda: d.state["FoB_Stat"] == 1 and not opto.writers)
        assert d.state["Opto_Stat"] == 0
        rest = tool_position(d)
        await stream(clock, d, fob, lambda t: (0.4, 0.4, 0.4), 0.2)
        assert d.teleop.engaged
        np.testing.assert_allclose(tool_position(d), rest, atol=1e-9)
        await stream(clock, d, fob, lambda t: (0.4, 0.4, 0.4 + 0.03 * min(1.0, t / 0.3)), 1.0)
        np.testing.assert_allclose(tool_position(d) - rest, [0, 0, 0.03], atol=1e-6)
        ihm_writer.close()
    finally:
        await conftest.stop_daemon(d)
        await opto.close()
        await fob.close()


async def test_igrip_mirror_and_ihm_telemetry_over_sockets() -> None:
    clock = SimulatedClock()
    igrip_lines: list[str] = []

    async def igrip_accept(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        while line := await reader.readline():
            igrip_lines.append(line.decode("ascii"))

    igrip = await asyncio.start_server(igrip_accept, "127.0.0.1", 0)
    igrip_port = igrip.sockets[0].getsockname()[1]
    d = make_daemon(clock, {}, igrip_port=igrip_port, SiteM=3)
    await d.start()
    try:
        ihm = await Lines.connect(d.ihm_listener.port)
        # IHM_Telem = 1, IGRIP = 1
        ihm.writer.write(b"10 1 1 3 1 1 0 0 0 0 1 0\n")
        await until(lambda: d.state["IHM_Telem"] == 1 and d.state["IGRIP"] == 1)
        await until(lambda: d.state["IGRIP_Stat"] == 1)
        for _ in range(10):
            await clock.advance(0.02)
        await until(lambda: len(ihm.lines) >= 5 and len(igrip_lines) >= 5)
        assert d.state["IHM_Telem_Stat"] == 1
        _, q_ihm = parse_telemetry(d.config.telemetry, ihm.lines[-1])
        q_igrip = parse_igrip_line(igrip_lines[-1], d.config.igrip)
        np.testing.assert_allclose(q_ihm, np.radians(START_DEG), atol=1e-5)
        np.testing.assert_allclose(q_igrip, np.radians(START_DEG), atol=1e-5)
        # IGRIP = 0: the mirror stops, its state follows
        ihm.writer.write(b"10 1 1 3 1 0 0 0 0 0 1 0\n")
        await until(lambda: d.state["IGRIP_Stat"] == 0)
        # IHM_Telem = 0: telemetry to the IHM stops, its state follows
        ihm.writer.write(b"10 0 1 3 1 0 0 0 0 0 1 0\n")
        await until(lambda: d.state["IHM_Telem"] == 0)
        await clock.advance(0.1)
        assert d.state["IHM_Telem_Stat"] == 0
        ihm.close()
    finally:
        await conftest.stop_daemon(d)
        igrip.close()
