"""The master-site client: connection states, bad lines, reconnection within 2 s, 100 N."""

from __future__ import annotations

from rx90tui.clock import SimulatedClock
from rx90tui.core.events import ConnectionChanged, StateChanged
from tests.conftest import LineClient, SiteServer, free_port, wait_for

POSE = "{t} 0.1 0.2 0.3 0.01 0.02 0.03\n"


class SleepWatch:
    """The site client's clock, telling when the client sleeps between two attempts (so the
    test moves the simulated time only then, never while a real connect is under way)."""

    def __init__(self, clock: SimulatedClock) -> None:
        self.clock, self.asleep = clock, False

    def __getattr__(self, name: str):
        return getattr(self.clock, name)

    async def sleep(self, seconds: float) -> None:
        self.asleep = True
        try:
            await self.clock.sleep(seconds)
        finally:
            self.asleep = False


async def advance_until(watch: SleepWatch, predicate, timeout_s: float) -> None:
    """Advance the simulated clock in 10 ms steps, each once the site client is asleep, until
    ``predicate()``; fail after ``timeout_s`` of that clock."""
    end = watch.clock.now() + timeout_s
    while True:
        await wait_for(lambda: predicate() or watch.asleep, what="the attempt done")
        if predicate():
            return
        assert watch.clock.now() < end, f"not within {timeout_s} s of the simulated clock"
        await watch.clock.advance(0.01)


async def test_site_down_when_selected_then_comes_back_within_two_seconds(daemon_factory) -> None:
    """The backoff's cap (1 s by default) waited on the daemon's simulated clock."""
    port, clock = free_port(), SimulatedClock()
    d = await daemon_factory(
        params={"SiteM": 0, "RobotRX90": 0}, site_ports={"opto": port}, clock=clock
    )
    watch = SleepWatch(clock)
    d.site_client.clock = watch
    await advance_until(watch, lambda: d.state["Opto_Stat"] == -1, 1.0)
    assert d.state["SockListen_Stat"] == 1
    # the site stays down long enough for the backoff to reach its cap (or any cap up to 6.4 s)
    await advance_until(watch, lambda: d.site_client.attempts >= 7, 10.0)
    site = await SiteServer().start(port)
    t0 = clock.now()
    await advance_until(watch, lambda: d.state["Opto_Stat"] == 1, 5.0)
    assert clock.now() - t0 < 2.0
    await site.stop()


async def test_samples_reach_the_stack_and_bad_lines_are_rejected(daemon_factory) -> None:
    site = await SiteServer().start()
    d = await daemon_factory(params={"SiteM": 0, "RobotRX90": 0}, site_ports={"opto": site.port})
    await wait_for(lambda: site.writers, what="daemon connected to the site")
    await wait_for(lambda: d.state["Opto_Stat"] == 1)
    site.send(POSE.format(t=1.0))
    site.send("1.01 0.1 0.2 nan 0 0 0\n")  # bad: nan
    site.send("1.02 0.1 0.2\n")  # bad: count
    site.send(POSE.format(t=1.03))
    await wait_for(lambda: d.stack.received == 2, what="two good samples")
    assert d.state.rejected["p1"] == 2
    assert d.stack.latest().pose.site_time == 1.03
    await site.stop()


async def test_site_drop_mid_line_loses_nothing_else_and_reconnects(daemon_factory) -> None:
    site = await SiteServer().start()
    d = await daemon_factory(params={"SiteM": 0, "RobotRX90": 0}, site_ports={"opto": site.port})
    await wait_for(lambda: site.writers)
    site.send(POSE.format(t=1.0) + "1.1 0.1 0.2")  # a complete line then half of one
    await wait_for(lambda: d.stack.received == 1)
    site.drop_clients()
    drops = []
    d.bus.subscribe(
        lambda e: drops.append(e) if e.payload.role == "site" and not e.payload.up else None,
        {ConnectionChanged},
    )
    await wait_for(lambda: site.connections == 2, timeout=3, what="reconnection")
    assert len(drops) == 1
    await wait_for(lambda: d.state["Opto_Stat"] == 1)
    assert (
        d.stack.received == 1 and d.state.rejected["p1"] == 0
    )  # the partial line was never applied
    await site.stop()


async def test_switching_site_disconnects_the_old_one(daemon_factory) -> None:
    opto, souris = await SiteServer().start(), await SiteServer().start()
    d = await daemon_factory(
        params={"SiteM": 0, "RobotRX90": 0}, site_ports={"opto": opto.port, "souris": souris.port}
    )
    await wait_for(lambda: d.state["Opto_Stat"] == 1)
    d.state.set_params({"SiteM": 2}, "console")
    await wait_for(
        lambda: d.state["Souris_Stat"] == 1 and d.state["Opto_Stat"] == 0, what="switched"
    )
    d.state.set_params({"SiteM": 3}, "console")
    await wait_for(
        lambda: d.state["Souris_Stat"] == 0 and d.state["SockListen_Stat"] == 0, what="no site"
    )
    await opto.stop(), await souris.stop()


async def test_100_for_the_connected_site_reconnects_it_there(daemon_factory) -> None:
    old, new = await SiteServer().start(), await SiteServer().start()
    d = await daemon_factory(params={"SiteM": 0, "RobotRX90": 0}, site_ports={"opto": old.port})
    await wait_for(lambda: d.state["Opto_Stat"] == 1)
    c = await LineClient.connect(d.ihm_listener.port)
    await c.send(f"100 0 {new.port} 127.0.0.1")
    await wait_for(lambda: new.connections == 1, what="connected to the new address")
    await wait_for(lambda: d.state["Opto_Stat"] == 1)
    assert d.state.platforms[0].port == new.port
    await c.close(), await old.stop(), await new.stop()


def opto_stat_changes(d) -> list[tuple[int, int]]:
    changes: list[tuple[int, int]] = []
    d.bus.subscribe(
        lambda e: (
            changes.append((e.payload.old, e.payload.new))
            if e.payload.name == "Opto_Stat"
            else None
        ),
        {StateChanged},
    )
    return changes


def site_drops(d) -> list[str]:
    drops: list[str] = []
    d.bus.subscribe(
        lambda e: (
            drops.append(e.payload.detail)
            if e.payload.role == "site" and not e.payload.up
            else None
        ),
        {ConnectionChanged},
    )
    return drops


async def test_deselecting_a_site_goes_1_to_0_and_says_the_daemon_closed_it(daemon_factory) -> None:
    """It used to report 1 -> -1 (a fault, to a Java IHM polling 1000) then 0, and log
    "closed by the site" although the daemon closed it."""
    site = await SiteServer().start()
    d = await daemon_factory(params={"SiteM": 0, "RobotRX90": 0}, site_ports={"opto": site.port})
    await wait_for(lambda: d.state["Opto_Stat"] == 1, what="connected")
    changes, drops = opto_stat_changes(d), site_drops(d)
    c = await LineClient.connect(d.ihm_listener.port)
    await c.send("10 0 1 3 0 0 0 0 0 0 1.0 0.0")  # SiteM 3: the site is deselected
    await wait_for(lambda: drops, what="the site disconnected")
    await wait_for(lambda: d.state["SockListen_Stat"] == 0, what="the site task ended")
    assert changes == [(1, 0)]
    assert drops == ["closed by the daemon"]
    assert (await c.ask_states())[4] == "0"
    await c.close(), await site.stop()


async def test_stopping_the_daemon_closes_the_site_1_to_0(daemon_factory) -> None:
    site = await SiteServer().start()
    d = await daemon_factory(params={"SiteM": 0, "RobotRX90": 0}, site_ports={"opto": site.port})
    await wait_for(lambda: d.state["Opto_Stat"] == 1, what="connected")
    changes, drops = opto_stat_changes(d), site_drops(d)
    await d.stop()
    assert changes == [(1, 0)] and drops == ["closed by the daemon"]
    await site.stop()


async def test_a_site_that_closes_is_still_a_fault(daemon_factory) -> None:
    site = await SiteServer().start()
    d = await daemon_factory(params={"SiteM": 0, "RobotRX90": 0}, site_ports={"opto": site.port})
    await wait_for(lambda: site.writers, what="connected")
    changes, drops = opto_stat_changes(d), site_drops(d)
    for w in site.writers:
        w.close()
    await wait_for(lambda: drops, what="the drop seen")
    assert drops == ["closed by the site"] and changes[0] == (1, -1)
    await site.stop()


async def test_a_position_beyond_ten_metres_is_a_bad_line_not_a_traceback(
    daemon_factory, caplog
) -> None:
    """Issue 18 point 4: ``t 1e308 1e308 1e308 0 0 0`` overflowed to -inf in the calibration
    transform and the pipeline logged a traceback for about half of 100 such lines. A
    position beyond ``[teleop] site_position_max_m`` (10 m) is rejected, counted, shown once
    for the burst; the arm follows the next good line."""
    import logging

    site = await SiteServer().start()
    d = await daemon_factory(params={"SiteM": 0, "RobotRX90": 1}, site_ports={"opto": site.port})
    await wait_for(lambda: site.writers and d.state["Opto_Stat"] == 1, what="site connected")
    with caplog.at_level(logging.INFO):
        for i in range(5):
            site.send(POSE.format(t=1.0 + i * 0.01))
        await wait_for(lambda: d.stack.received == 5, what="good samples")
        for i in range(100):
            site.send(f"{2 + i * 0.01} 1e308 1e308 1e308 0 0 0\n")
        site.send("3.5 0.1 0.2 10.5 0 0 0\n")  # beyond the bound on one axis
        site.send(POSE.format(t=3.6))
        await wait_for(lambda: d.stack.received == 6, what="the good line after the burst")
    assert d.state.rejected["p1"] == 101 and d.teleop.errors == 0
    assert not [r for r in caplog.records if r.exc_info], "a traceback was logged"
    shown = [r.getMessage() for r in caplog.records if "beyond ±10 m" in r.getMessage()]
    assert len(shown) == 2, shown
    assert "a position beyond ±10 m (no tracker measures that far)" in shown[0]
    assert "101 lines with a position beyond ±10 m in that burst (all rejected)" in shown[1]
    await site.stop()


async def test_the_position_bound_is_the_configured_one(daemon_factory, caplog) -> None:
    """Issue 18 point 4: the bound is ``[teleop] site_position_max_m``, not a constant: at
    2 m, a line 2.5 m out is rejected and named with that bound; 1.9 m is followed."""
    import logging

    site = await SiteServer().start()
    d = await daemon_factory(
        params={"SiteM": 0, "RobotRX90": 1},
        site_ports={"opto": site.port},
        teleop={"site_position_max_m": 2.0},
    )
    await wait_for(lambda: site.writers and d.state["Opto_Stat"] == 1, what="site connected")
    with caplog.at_level(logging.INFO):
        site.send("1.0 0.1 0.2 2.5 0 0 0\n")
        site.send("1.1 1.9 0.2 0.3 0 0 0\n")
        await wait_for(lambda: d.stack.received == 1, what="the line within the bound")
    assert d.state.rejected["p1"] == 1
    assert any("beyond ±2 m" in r.getMessage() for r in caplog.records), caplog.text
    await site.stop()
