"""The one fixed-rate loop (issue 21): ``clock.ticks(period)`` — deadlines without drift, and
a late wake-up skips the ticks it slept through and counts them (never a burst)."""

from __future__ import annotations

import asyncio

import pytest

from rx90tui.clock import SimulatedClock, Tick, ticks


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
