"""The IGRIP mirror: a TCP client to the simulation host, one line of six joints per tick.

While ``IGRIP`` is 1 the daemon connects to ``[igrip] host:port`` (a
:class:`~rx90tui.net.reconnect.ReconnectingClient`: capped exponential backoff, failures
logged at WARNING once then rate-limited) and sends, at every telemetry tick, one line of the
six measured joint angles in the format of ``[igrip]`` (default ``q1 q2 q3 q4 q5 q6\\n``,
radians, ``%.6f``). ``IGRIP_Stat`` is 1 while connected, -1 after a failed attempt or a drop,
0 when off (switching it off goes 1 → 0).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Sequence

from rx90tui.clock import Clock
from rx90tui.core.state import DaemonState
from rx90tui.net.reconnect import Opener, ReconnectingClient
from rx90tui.protocols.p2_telemetry import IgripFormat, format_igrip_line

log = logging.getLogger("rx90tui.igrip")


class IgripClient(ReconnectingClient):
    """The mirror's connection to ``address`` (host, port), sending with :meth:`send`."""

    def __init__(
        self,
        state: DaemonState,
        clock: Clock,
        address: tuple[str, int],
        fmt: IgripFormat,
        *,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 1.0,
        buffer_limit: int = 256 * 1024,
        open_connection: Opener | None = None,
    ) -> None:
        super().__init__(
            state,
            clock,
            role="igrip",
            stat_name="IGRIP_Stat",
            log=log,
            backoff_initial_s=backoff_initial_s,
            backoff_max_s=backoff_max_s,
            open_connection=open_connection,
        )
        self._address = address
        self.fmt = fmt
        self.buffer_limit = buffer_limit
        self._writer: asyncio.StreamWriter | None = None
        self.sent = 0

    def address(self) -> tuple[str, int]:
        return self._address

    def send(self, q_rad: Sequence[float]) -> bool:
        """Send one line of six joint angles (radians); False if not connected or dropped."""
        writer = self._writer
        if writer is None or writer.transport.is_closing():
            return False
        if writer.transport.get_write_buffer_size() > self.buffer_limit:
            log.warning("igrip %s:%s stopped reading; reconnecting", *self._address)
            writer.transport.abort()
            return False
        writer.write(format_igrip_line(q_rad, self.fmt).encode("ascii"))
        self.sent += 1
        return True

    def on_up(self, source: str, writer: asyncio.StreamWriter) -> None:
        self._writer = writer

    def on_down(self, source: str, why: str) -> None:
        self._writer = None

    async def session(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, source: str
    ) -> str:
        """The mirror only sends: read (and drop) whatever comes back, to see the close."""
        while await reader.read(4096):
            pass
        return "closed by the IGRIP host"
