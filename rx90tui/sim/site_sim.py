"""A simulated master site: a TCP server streaming P1 lines of a smooth, bounded hand motion.

Used by ``rx90tui site-sim`` (stand-alone) and by ``--demo`` (in-process). Every connected
client receives the same stream ``time x y z phi theta psi`` (s, m, rad; SPEC §3 P1). The
motion is a slow Lissajous figure around ``centre_m`` of half-width ``amplitude_m``, with a
small wobble of the orientation — smooth (every derivative bounded) and bounded, so the arm
can follow it in relative mode from any engagement pose.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass

from rx90tui.clock import Clock, MonotonicClock
from rx90tui.net.broadcast import LineBroadcaster
from rx90tui.net.outbox import Outbox
from rx90tui.protocols.p1_site import PoseSample, format_pose_line

log = logging.getLogger("rx90tui.site_sim")


@dataclass(frozen=True)
class HandMotion:
    """The simulated hand: position (m) and RPY (rad) as smooth functions of time (s)."""

    centre_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude_m: float = 0.08
    period_s: float = 8.0
    wobble_rad: float = 0.15

    def at(self, t: float) -> PoseSample:
        # The mapping is relative to wherever the arm engages, and it engages at any phase
        # (the site selected, a clutch released, a hold cleared): so the hand may move from
        # the engagement point by the motion's whole width, either way, on every axis. From
        # the default start pose the arm is well out in front (0.72 m), so out there (x) the
        # motion is narrow: one engaged at its nearest point never reaches the stretched
        # elbow. Sideways (y) and up-down (z) cost little reach (issue 18: engaged half a
        # cycle in, the old motion took the wrist to 0.9 m every cycle).
        w = 2 * math.pi / self.period_s
        a = self.amplitude_m
        cx, cy, cz = self.centre_m
        return PoseSample(
            site_time=t,
            x=cx + 0.2 * a * math.sin(w * t + math.pi / 2) - 0.2 * a,
            y=cy + a * math.sin(w * t),
            z=cz + a * math.sin(2 * w * t) / 2,
            phi=self.wobble_rad * math.sin(w * t / 2) ** 2,
            theta=0.0,
            psi=self.wobble_rad * math.sin(w * t) / 2,
        )


class SiteSimulator:
    """Serves :class:`HandMotion` at ``rate_hz`` to every client of ``host:port``."""

    def __init__(
        self,
        host: str,
        port: int,
        rate_hz: float = 100.0,
        motion: HandMotion | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.host = host
        self.clock = clock if clock is not None else MonotonicClock()
        #: stream periods skipped because the loop woke a whole period late or more
        self.missed_ticks = 0
        self.rate_hz = rate_hz
        self.motion = motion or HandMotion()
        self.server = LineBroadcaster("site-sim", host, port, log)
        self._streamer: asyncio.Task | None = None
        self.sent = 0

    @property
    def bound_port(self) -> int:
        return self.server.bound_port

    @property
    def outbox(self) -> Outbox:
        """The connected clients (a daemon's site client among them)."""
        return self.server.outbox

    async def start(self) -> None:
        await self.server.listen()
        self._streamer = asyncio.ensure_future(self._stream())
        log.info(
            "simulated master site on %s:%d at %g Hz", self.host, self.bound_port, self.rate_hz
        )

    async def _stream(self) -> None:
        t0 = self.clock.now()
        async for tick in self.clock.ticks(1.0 / self.rate_hz):
            self.missed_ticks += tick.missed  # suspended: skip ahead instead of bursting
            if self.server.outbox.clients:
                line = format_pose_line(self.motion.at(tick.now - t0)).encode("ascii")
                self.sent += self.server.send(line)

    async def stop(self) -> None:
        if self._streamer is not None:
            self._streamer.cancel()
            await asyncio.gather(self._streamer, return_exceptions=True)
        await self.server.close()


async def serve_forever(host: str, port: int, rate_hz: float) -> None:
    sim = SiteSimulator(host, port, rate_hz)
    await sim.start()
    try:
        await asyncio.Event().wait()
    finally:
        await sim.stop()
