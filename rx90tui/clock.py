"""One injectable clock for everything time-dependent (SPEC §7).

Every loop, timeout and time stamp in the daemon reads time through a :class:`Clock`, so that
tests drive time-dependent logic (``Retard``, the watchdog, trajectories) on a
:class:`SimulatedClock`, deterministically and fast. Only benchmarks measure wall time.

Every fixed-rate loop runs on :func:`ticks` (``clock.ticks(period)``), with one drift policy:
deadlines at ``start + k × period`` (no drift from adding periods up); a tick that wakes a
whole period or more late skips the deadlines it slept through and says how many
(:attr:`Tick.missed`) — never a burst of catch-up ticks. :func:`thread_ticks` is the same
loop for a thread of its own on the real clock (the motion controller's 4 ms cycle).
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import threading
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class Tick:
    """One tick of a fixed-rate loop: ``deadline`` the due time it stands for (the latest
    ``start + k × period`` not after it ran), ``now`` when it ran, ``late_s`` how late it
    woke after its first due time, ``missed`` the whole periods skipped before it."""

    deadline: float
    now: float
    late_s: float
    missed: int


def _tick(start: float, k: int, period_s: float, now: float) -> tuple[Tick, int]:
    """The tick for a wake-up at ``now`` aimed at deadline ``k``, and the next ``k``: the one
    drift policy (the module docstring)."""
    deadline = start + k * period_s
    late = now - deadline
    missed = int(late // period_s) if late >= period_s else 0
    if missed:
        k += missed
        deadline = start + k * period_s
    return Tick(deadline, now, late, missed), k + 1


def _check_period(period_s: float) -> None:
    if not period_s > 0.0:
        raise ValueError(f"a tick period must be positive, got {period_s!r}")


async def ticks(clock: Clock, period_s: float) -> AsyncIterator[Tick]:
    """Ticks every ``period_s`` of ``clock``'s time, from now, until the caller stops; the
    module docstring gives the policy (skip missed ticks, count them)."""
    _check_period(period_s)
    start = clock.now()
    k = 1
    while True:
        await clock.sleep_until(start + k * period_s)
        tick, k = _tick(start, k, period_s, clock.now())
        yield tick


def thread_ticks(period_s: float, stop: threading.Event) -> Iterator[Tick]:
    """:func:`ticks` on the real clock (``time.monotonic``) for a thread of its own: each
    wait blocks the calling thread (never an event loop), and ends early when ``stop`` is
    set, which ends the iteration."""
    _check_period(period_s)
    start = time.monotonic()
    k = 1
    while True:
        wait = start + k * period_s - time.monotonic()
        if (wait > 0.0 and stop.wait(wait)) or stop.is_set():
            return
        tick, k = _tick(start, k, period_s, time.monotonic())
        yield tick


class Backoff:
    """Capped exponential backoff, the one retry policy of the device threads and the TCP
    clients: :meth:`next` gives ``initial_s``, then twice the last wait after each failure,
    at most ``max_s``; :meth:`reset` after a success starts over."""

    def __init__(self, initial_s: float, max_s: float) -> None:
        if not 0.0 < initial_s <= max_s:
            raise ValueError(f"a backoff needs 0 < initial ≤ max, got {initial_s}, {max_s}")
        self.initial_s = initial_s
        self.max_s = max_s
        self._next_s = initial_s

    def next(self) -> float:
        """The wait before the next try (and the one after it doubles)."""
        wait = self._next_s
        self._next_s = min(self.max_s, wait * 2.0)
        return wait

    def reset(self) -> None:
        self._next_s = self.initial_s


class Clock(Protocol):
    """A source of monotonic time in seconds, and a way to wait on it."""

    def now(self) -> float:
        """Monotonic seconds (arbitrary origin)."""
        ...

    def wall(self) -> float:
        """Wall-clock seconds since the Unix epoch (for records only, never for control)."""
        ...

    async def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of this clock's time."""
        ...

    async def sleep_until(self, deadline: float) -> None:
        """Wait until ``now() >= deadline``."""
        ...

    def ticks(self, period_s: float) -> AsyncIterator[Tick]:
        """Ticks every ``period_s``: the one fixed-rate loop (:func:`ticks`)."""
        ...


class MonotonicClock:
    """The real clock: ``time.monotonic`` and asyncio's sleep."""

    def now(self) -> float:
        return time.monotonic()

    def wall(self) -> float:
        return time.time()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds))

    async def sleep_until(self, deadline: float) -> None:
        await asyncio.sleep(max(0.0, deadline - time.monotonic()))

    def ticks(self, period_s: float) -> AsyncIterator[Tick]:
        """Ticks every ``period_s`` (:func:`ticks`)."""
        return ticks(self, period_s)


class SimulatedClock:
    """A clock that only moves when a test advances it.

    Sleepers wait on futures keyed by deadline; :meth:`advance` moves time forward in steps,
    waking each sleeper at its deadline in order and letting the event loop run the woken
    tasks before time moves on, so that a 4 ms control loop advanced by one second runs exactly
    250 cycles.
    """

    def __init__(self, start: float = 1000.0, wall_start: float = 1.7e9) -> None:
        self._now = start
        self._wall_offset = wall_start - start
        self._sleepers: list[tuple[float, int, asyncio.Future[None]]] = []
        self._seq = itertools.count()

    def now(self) -> float:
        return self._now

    def wall(self) -> float:
        return self._now + self._wall_offset

    async def sleep(self, seconds: float) -> None:
        await self.sleep_until(self._now + max(0.0, seconds))

    async def sleep_until(self, deadline: float) -> None:
        if deadline <= self._now:
            await asyncio.sleep(0)
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._sleepers, (deadline, next(self._seq), fut))
        try:
            await fut
        finally:
            if not fut.done():
                fut.cancel()

    def ticks(self, period_s: float) -> AsyncIterator[Tick]:
        """Ticks every ``period_s`` (:func:`ticks`)."""
        return ticks(self, period_s)

    async def _settle(self, rounds: int = 4) -> None:
        for _ in range(rounds):
            await asyncio.sleep(0)

    async def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds``, waking every sleeper whose deadline passes."""
        target = self._now + seconds
        await self._settle()
        while self._sleepers and self._sleepers[0][0] <= target:
            deadline, _, fut = heapq.heappop(self._sleepers)
            if fut.cancelled():
                continue
            self._now = max(self._now, deadline)
            fut.set_result(None)
            await self._settle()
        self._now = target
        await self._settle()

    async def run_until(self, predicate, timeout: float, step: float = 0.001) -> bool:
        """Advance in ``step`` increments until ``predicate()`` is true or ``timeout`` passes."""
        end = self._now + timeout
        while self._now < end:
            if predicate():
                return True
            await self.advance(step)
        return bool(predicate())

    @property
    def pending(self) -> int:
        return sum(1 for *_, f in self._sleepers if not f.done())
