"""``rx90tui replay FILE``: a recorded session's master-site samples, served as a P1 master site.

The server listens like a real tracker (Optotrak, Flock of Birds, 3D mouse: the daemon is the
client, SPEC §3 P1). When the first client connects it streams the recorded ``sample`` lines,
byte for byte as the daemon received them, at their recorded arrival times (the daemon's
monotonic ``t``) divided by ``speed``; clients that connect later join the stream where it is.
When the last line is sent the replay is finished; the command then closes its connections.

Timing: every line due by now is sent, then the server sleeps until the next is due, so a
1 kHz session is replayed without drift (late lines are sent at once, never skipped).
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rx90tui.clock import Clock, MonotonicClock
from rx90tui.core.events import SampleReceived
from rx90tui.core.platforms import PLATFORM_KEYS
from rx90tui.net.broadcast import LineBroadcaster
from rx90tui.record.format import SessionReader

log = logging.getLogger("rx90tui.replay")

MAX_SPEED = 1000.0


@dataclass(frozen=True)
class ReplayLine:
    """One recorded P1 line: ``offset_s`` after the first replayed one (recorded timing)."""

    offset_s: float
    site: int
    raw: bytes  # with its "\n"


@dataclass(frozen=True)
class RecordedSamples:
    """The samples of a session to replay, and where the session's site listened."""

    lines: list[ReplayLine]
    site: int | None  # the site of the first sample (None: no sample)
    header: dict[str, Any]
    problems: int  # damaged lines the reader skipped

    @property
    def duration_s(self) -> float:
        return self.lines[-1].offset_s if self.lines else 0.0

    def recorded_port(self) -> int | None:
        """The port the recorded session's daemon connected to for this site (from the header)."""
        if self.site is None:
            return None
        names = {number: name for name, number in PLATFORM_KEYS.items()}
        platform = (
            self.header.get("config", {}).get("platforms", {}).get(names.get(self.site, ""), {})
        )
        port = platform.get("port") if isinstance(platform, dict) else None
        return port if isinstance(port, int) and 1 <= port <= 65535 else None


def load_samples(path: str | Path, site: int | None = None) -> RecordedSamples:
    """Read the ``sample`` events of a session (of ``site`` only, if given), in order.

    Raises :class:`~rx90tui.record.format.SessionFormatError` for a file that is not a session.
    """
    reader = SessionReader(path)
    lines: list[ReplayLine] = []
    t0: float | None = None
    first_site: int | None = None
    for event in reader:
        sample = event.payload
        if not isinstance(sample, SampleReceived):
            continue
        raw, event_site = sample.raw, sample.site
        if not isinstance(raw, str) or not isinstance(event_site, int):
            continue
        if site is not None and event_site != site:
            continue
        if t0 is None:
            t0, first_site = event.t, event_site
        # recorded raw lines are ASCII (the daemon rejected anything else) without terminator
        lines.append(ReplayLine(event.t - t0, event_site, raw.encode("ascii", "replace") + b"\n"))
    return RecordedSamples(lines, first_site, reader.header, len(reader.problems))


class ReplayServer:
    """Serves ``lines`` on ``host:port`` at their recorded timing divided by ``speed``."""

    def __init__(
        self,
        lines: list[ReplayLine],
        host: str = "127.0.0.1",
        port: int = 0,
        speed: float = 1.0,
        clock: Clock | None = None,
    ) -> None:
        if not 0.0 < speed <= MAX_SPEED:
            raise ValueError(f"speed must be within (0, {MAX_SPEED:g}], got {speed!r}")
        self.lines = lines
        self.host = host
        self.port = port
        self.speed = speed
        self.clock: Clock = clock or MonotonicClock()
        self.server = LineBroadcaster("replay", host, port, log)
        self.sent = 0  # lines streamed (each counted once, whatever the number of clients)
        self.finished = asyncio.Event()
        self._streamer: asyncio.Task | None = None

    @property
    def bound_port(self) -> int:
        return self.server.bound_port

    async def start(self) -> None:
        await self.server.listen()
        self._streamer = asyncio.ensure_future(self._stream())

    async def _stream(self) -> None:
        await self.server.first_client.wait()
        start = self.clock.now()
        index, count = 0, len(self.lines)
        while index < count:
            now = self.clock.now()
            elapsed = (now - start) * self.speed  # in recorded seconds
            batch = []
            while index < count and self.lines[index].offset_s <= elapsed:
                batch.append(self.lines[index].raw)
                index += 1
            if batch:
                self.server.send(b"".join(batch))
                self.sent += len(batch)
            if index < count:
                await self.clock.sleep_until(start + self.lines[index].offset_s / self.speed)
        log.info("replay finished: %d lines sent", self.sent)
        self.finished.set()

    async def stop(self) -> None:
        if self._streamer is not None:
            self._streamer.cancel()
            await asyncio.gather(self._streamer, return_exceptions=True)
        await self.server.close()


async def run_replay(samples: RecordedSamples, host: str, port: int, speed: float) -> int:
    """Serve ``samples`` until they are all sent (the ``rx90tui replay`` command); exit code."""
    server = ReplayServer(samples.lines, host, port, speed)
    try:
        await server.start()
    except OSError as exc:
        log.error("cannot listen on %s:%s: %s", host, port, exc)
        return 1
    try:
        log.info(
            "replaying %d samples (%.1f s recorded, %.1f s at speed %g) on %s:%d; "
            "waiting for the daemon to connect",
            len(samples.lines), samples.duration_s, samples.duration_s / speed, speed, host, server.bound_port,
        )  # fmt: skip
        await server.finished.wait()
        await asyncio.sleep(0)  # let the transports take the last lines
        return 0
    finally:
        await server.stop()


__all__ = [
    "RecordedSamples",
    "ReplayLine",
    "ReplayServer",
    "load_samples",
    "run_replay",
    "MAX_SPEED",
]
