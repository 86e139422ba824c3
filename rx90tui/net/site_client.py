"""The master-site client (SPEC §3 P1): connects to the selected site and reads pose lines.

A :class:`~rx90tui.net.reconnect.ReconnectingClient`: reconnects with capped exponential
backoff after a refusal or a drop (cap 1 s by default, so that a site that comes back is
reconnected within 2 s), and logs why an attempt failed at WARNING, once, then rate-limited.
Keeps the site's ``*_Stat`` state (1 connected, -1 last attempt failed or the site dropped,
0 not selected — a site the daemon disconnects goes 1 → 0) and ``SockListen_Stat`` (1 while
this listening task runs) true to what is happening.
"""

from __future__ import annotations

import asyncio
import functools
import logging
from collections.abc import Callable

from rx90tui.clock import Clock
from rx90tui.core.platforms import PLATFORM_NAMES, SITE_STATE
from rx90tui.core.state import DaemonState
from rx90tui.net.linereader import parsed_lines
from rx90tui.net.reconnect import Opener, ReconnectingClient
from rx90tui.protocols.lines import MAX_LINE_BYTES
from rx90tui.protocols.p1_site import PoseSample, parse_pose_line

log = logging.getLogger("rx90tui.site")

SampleHandler = Callable[[int, PoseSample, str], None]
ConnectionHandler = Callable[[int, bool], None]


class SiteClient(ReconnectingClient):
    """One connection task for one master site (platform 0, 1 or 2)."""

    def __init__(
        self,
        state: DaemonState,
        clock: Clock,
        site: int,
        *,
        on_sample: SampleHandler,
        on_connection: ConnectionHandler,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 1.0,
        connect_timeout_s: float = 1.0,
        open_connection: Opener | None = None,
        max_position_m: float = 10.0,
    ) -> None:
        super().__init__(
            state,
            clock,
            role="site",
            stat_name=SITE_STATE[site],
            log=log,
            backoff_initial_s=backoff_initial_s,
            backoff_max_s=backoff_max_s,
            connect_timeout_s=connect_timeout_s,
            open_connection=open_connection,
        )
        self.site = site
        #: ``[teleop] site_position_max_m``: a position beyond it on any axis is bad input
        self.max_position_m = max_position_m
        self._far_in_burst = 0  # lines beyond it since the last good one
        self.on_sample = on_sample
        self.on_connection = on_connection
        self.lines = 0

    @property
    def name(self) -> str:
        return PLATFORM_NAMES[self.site]

    def address(self) -> tuple[str, int]:
        entry = self.state.platforms[self.site]
        return entry.host, entry.port

    def source(self, host: str, port: int) -> str:
        return f"site {self.name} {host}:{port}"

    def peer(self, host: str, port: int) -> str:
        return self.source(host, port)

    def on_started(self) -> None:
        self.state.set_state("SockListen_Stat", 1)

    def on_connect_failed(self, source: str, reason: str) -> None:
        self.state.set_platform_connected(self.site, False, f"connect failed: {reason}")

    def on_up(self, source: str, writer: asyncio.StreamWriter) -> None:
        self.state.set_platform_connected(self.site, True, "connected")
        self.on_connection(self.site, True)

    def on_down(self, source: str, why: str) -> None:
        self.state.set_platform_connected(self.site, False, why)
        self.on_connection(self.site, False)

    def on_ended(self) -> None:
        self.state.set_platform_connected(self.site, False, "not selected")
        self.state.set_state("SockListen_Stat", 0)

    async def session(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, source: str
    ) -> str:
        """Read pose lines until the site closes; a bad line is rejected, the link kept."""
        self._far_in_burst = 0
        reject = functools.partial(self.state.reject, "p1", source)
        async for raw, sample in parsed_lines(reader, parse_pose_line, reject, MAX_LINE_BYTES):
            if self._too_far(sample, source, raw):
                continue
            self.lines += 1
            self.on_sample(self.site, sample, raw.decode("ascii").rstrip("\r\n"))
        return "closed by the site"

    def _too_far(self, sample: PoseSample, source: str, raw: bytes) -> bool:
        """A position beyond ``max_position_m``: rejected and counted; the first of a burst
        is shown like any bad line, the rest are counted, and said when a good line ends the
        burst (a site sending only such lines would flood the log otherwise)."""
        bound = self.max_position_m
        if max(abs(sample.x), abs(sample.y), abs(sample.z)) <= bound:
            if self._far_in_burst > 1:
                log.warning(
                    "%s: %d lines with a position beyond ±%g m in that burst (all rejected)",
                    source,
                    self._far_in_burst,
                    bound,
                )
            self._far_in_burst = 0
            return False
        self._far_in_burst += 1
        if self._far_in_burst == 1:
            why = f"a position beyond ±{bound:g} m (no tracker measures that far)"
            self.state.reject("p1", source, why, raw)
        else:
            self.state.rejected["p1"] += 1
        return True
