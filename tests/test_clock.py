"""The one fixed-rate loop (issue 21): ``clock.ticks(period)`` — deadlines without drift, and
a late wake-up skips the ticks it slept through and counts them (never a burst)."""

from __future__ import annotations

import asyncio

import pytest

from rx90tui.clock import SimulatedClock, Tick, ticks
from rx90tui.drivers.optotrak import BodyLayout
from rx90tui.drivers.spacemouse import SpaceMouseDriver
from rx90tui.drivers.stream import P1Stream
from rx90tui.sim.optotrak_sim import SimulatedSource, default_simulator
from rx90tui.sim.site_sim import SiteSimulator


async def collect(
    clock: SimulatedClock, period: float, stall_at: int | None, stall_s: float, seconds: float
) -> list[Tick]:
    got: list[Tick] = []

    async def loop() -> None:
        async for tick in clock.ticks(period):
            got.append(tick)
            if len(got) == stall_at:
                clock._now += stall_s  # the loop's thread was held: time went on unseen

    task = asyncio.ensure_future(loop())
    await clock.advance(seconds)
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    return got


async def test_ticks_keep_their_period_without_drift() -> None:
    clock = SimulatedClock(start=10.0)
    got = await collect(clock, 0.004, None, 0.0, 1.0)
    assert len(got) == 250
    assert all(t.missed == 0 and t.late_s == 0.0 for t in got)
    assert got[-1].deadline == pytest.approx(10.0 + 250 * 0.004, abs=1e-9)


async def test_a_stall_skips_the_missed_ticks_and_counts_them() -> None:
    clock = SimulatedClock(start=10.0)
    got = await collect(clock, 0.004, 3, 0.0425, 0.2)  # 10.6 periods unseen after tick 3
    late = got[3]  # due at 10.016, woken at 10.0545: 9.6 periods late
    assert late.missed == 9 and late.late_s == pytest.approx(0.0385, abs=1e-9)
    # the tick stands for the latest deadline due; the next one is a period later: no burst
    assert late.deadline == pytest.approx(10.0 + 13 * 0.004)
    assert got[4].deadline == pytest.approx(late.deadline + 0.004)
    assert [t.missed for t in got[4:]] == [0] * len(got[4:])
    # every deadline stays on the grid start + k × period
    for t in got:
        k = (t.deadline - 10.0) / 0.004
        assert k == pytest.approx(round(k), abs=1e-6)


async def test_a_period_must_be_positive() -> None:
    with pytest.raises(ValueError):
        await ticks(SimulatedClock(), 0.0).__anext__()


async def test_the_stand_ins_and_the_3d_mouse_run_on_the_injected_clock() -> None:
    """The simulated site, the simulated Optotrak and the 3D mouse's stream tick on the clock
    they are given: one simulated second is exactly one second of their rate, no wall time."""
    clock = SimulatedClock(start=50.0)
    frames: list[float] = []
    source = SimulatedSource(default_simulator(BodyLayout(), seed=1), 100.0, clock=clock)

    async def take() -> None:
        async for frame in source.frames():
            frames.append(frame.time_s)

    sent: list[object] = []

    class Counting(P1Stream):
        def send(self, sample) -> None:  # type: ignore[override]
            sent.append(sample)

    mouse = SpaceMouseDriver(
        Counting("spacemouse", "127.0.0.1", 0), spnav="/nonexistent", rate_hz=50.0, clock=clock
    )
    site = SiteSimulator("127.0.0.1", 0, rate_hz=100.0, clock=clock)
    await site.start()
    await mouse.start()
    task = asyncio.ensure_future(take())
    try:
        await clock.advance(1.0)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await mouse.stop()
        await site.stop()
    assert len(frames) == 100
    assert frames[-1] == pytest.approx(1.0)  # body time follows the clock, not the wall
    assert len(sent) == 50
    assert [s.site_time for s in sent[-2:]] == pytest.approx([50.98, 51.0])
    assert site.missed_ticks == source.missed_ticks == mouse.missed_ticks == 0
