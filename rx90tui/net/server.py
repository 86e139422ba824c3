"""A listening socket that can be re-opened at a new address, with an allow-list and a limit.

Used for the legacy IHM port and the DREAMS port. Binding defaults to 127.0.0.1 (the platform
table's default address); moving the listener (``100 3 …`` / ``100 4 …``, SPEC §2.2) opens the
new socket first and closes the old one only if that worked, and leaves the connections that
are already open alone.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
from collections.abc import Awaitable, Callable

from rx90tui.net import streams

Handler = Callable[[asyncio.StreamReader, asyncio.StreamWriter, str], Awaitable[None]]


def peer_name(writer: asyncio.StreamWriter) -> str:
    peer = writer.get_extra_info("peername")
    if isinstance(peer, tuple) and len(peer) >= 2:
        return f"{peer[0]}:{peer[1]}"
    return str(peer)


class Listener:
    """One listening endpoint of the daemon (``role`` is ``"ihm"`` or ``"dreams"``)."""

    def __init__(
        self,
        role: str,
        handler: Handler,
        *,
        allow: tuple[str, ...] = (),
        max_clients: int = 16,
        log: logging.Logger,
    ) -> None:
        self.role = role
        self._handler = handler
        self._allow = [ipaddress.ip_network(a, strict=False) for a in allow]
        self.max_clients = max_clients
        self.log = log
        self._server: asyncio.Server | None = None
        self.address: tuple[str, int] | None = None
        self._tasks: set[asyncio.Task] = set()
        self._closing = False  # close() began: the connections' cancellation is ours
        self.refused = 0

    @property
    def port(self) -> int | None:
        """The port actually bound (useful when configured as 0: an ephemeral port)."""
        if self._server is None or not self._server.sockets:
            return None
        return self._server.sockets[0].getsockname()[1]

    @property
    def listening(self) -> bool:
        return self._server is not None

    def _allowed(self, host: str) -> bool:
        if not self._allow:
            return True
        try:
            addr = ipaddress.ip_address(host)
        except ValueError:
            return False
        return any(addr in net for net in self._allow)

    async def open(self, host: str, port: int) -> None:
        """Listen at ``host:port``; on failure the previous socket (if any) stays open."""
        self._closing = False
        server = await streams.start_server(self._accept, host, port, limit=1 << 16)
        old, self._server = self._server, server
        self.address = (host, port)
        # the logger is named after the role (rx90tui.ihm): the message does not repeat it
        self.log.info("listening on %s:%s", host, self.port)
        if old is not None:
            old.close()  # existing connections stay open (SPEC §2.2)

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = peer_name(writer)
        host = peer.rsplit(":", 1)[0]
        if not self._allowed(host):
            self.refused += 1
            self.log.warning("refused %s (not in the allow-list)", peer)
            writer.close()
            return
        if len(self._tasks) >= self.max_clients:
            self.refused += 1
            self.log.warning("refused %s (limit of %d clients)", peer, self.max_clients)
            writer.close()
            return
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        try:
            await self._handler(reader, writer, peer)
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        except asyncio.CancelledError:
            if not self._closing:
                raise
            # Our own close() cancelled it: end the task normally. A connection task that
            # ends cancelled is logged as an ERROR traceback by CPython 3.11's start_server
            # (its done-callback calls task.exception() on it): one per client connected
            # when the daemon stopped, seen with two IHM clients.
        finally:
            self._tasks.discard(task)
            writer.close()

    async def close(self) -> None:
        """Stop listening and close every connection."""
        self._closing = True
        if self._server is not None:
            self._server.close()
            self._server = None
        for task in list(self._tasks):
            task.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
