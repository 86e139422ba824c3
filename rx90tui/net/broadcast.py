"""A TCP server that streams the same lines to every client and ignores what they send.

The shape of a master site (P1): the simulated site (``rx90tui site-sim``, ``--demo``) and the
replay of a recorded session (``rx90tui replay``) are both one of these with a different
source of lines. Clients that stop reading are dropped (see :class:`~rx90tui.net.outbox.Outbox`).
"""

from __future__ import annotations

import asyncio
import logging

from rx90tui.net.outbox import Outbox
from rx90tui.net.server import peer_name


class LineBroadcaster:
    """Listens on ``host:port`` (port 0: any free port, see :attr:`bound_port`)."""

    def __init__(
        self, role: str, host: str, port: int, log: logging.Logger, buffer_limit: int = 1 << 20
    ) -> None:
        self.role = role
        self.host = host
        self.port = port
        self.log = log
        self.outbox = Outbox(role, buffer_limit, log)
        self.first_client = asyncio.Event()
        self.connections = 0
        self._server: asyncio.Server | None = None
        self._handlers: set[asyncio.Task] = set()

    @property
    def bound_port(self) -> int:
        assert self._server is not None
        return self._server.sockets[0].getsockname()[1]

    async def listen(self) -> None:
        self._server = await asyncio.start_server(self._accept, self.host, self.port)

    def send(self, data: bytes) -> int:
        """Write ``data`` to every client; return how many received it."""
        return self.outbox.send(data)

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.connections += 1
        task = asyncio.current_task()
        if task is not None:
            self._handlers.add(task)
        client = self.outbox.add(self.connections, peer_name(writer), writer)
        self.log.info("%s: client %s connected", self.role, client.peer)
        self.first_client.set()
        try:
            while await reader.read(4096):  # a site ignores what its client sends
                pass
        except ConnectionError:
            pass  # the client went: the finally below forgets it (a cancellation propagates)
        finally:
            self.outbox.remove(client.client_id)
            writer.close()
            self._handlers.discard(task)

    async def close(self) -> None:
        """Stop listening and close every client; each handler sees its end."""
        if self._server is not None:
            self._server.close()
            self._server = None
        for client in list(self.outbox.clients.values()):
            client.writer.close()
        if self._handlers:
            await asyncio.wait(list(self._handlers), timeout=2.0)
