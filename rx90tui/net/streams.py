"""asyncio streams whose last request survives the connection's loss.

A client that sends a request and closes at once (a console's STOP as its terminal dies, an
IHM client that sends one line and leaves) must have that request served. asyncio loses it
when a write of ours fails first: the write meets the closed peer (EPIPE), the transport
stops reading at once (``_force_close`` cancels the pending read), and the bytes the peer sent
are left unread in the kernel. The protocol here reads what the socket still holds, at the
moment the connection is lost and before the socket is closed, and hands it to the reader;
:func:`rx90tui.net.linereader.read_lines` then serves its complete lines before the error.

Measured before the fix (``tests/test_streams.py`` makes the race every time): about one
request in 400 was lost when telemetry went out from the control thread while the client
closed.
"""

from __future__ import annotations

import asyncio
import os
import socket
from collections.abc import Awaitable, Callable
from typing import Any

ClientCallback = Callable[[asyncio.StreamReader, asyncio.StreamWriter], Awaitable[None]]

#: the most read from a lost connection's socket: a request or two, never a flood
UNREAD_LIMIT = 1 << 20


def read_unread(sock: Any, limit: int = UNREAD_LIMIT) -> bytes:
    """What ``sock`` (non-blocking) still holds to be read, up to ``limit`` bytes; ``b""``
    if nothing, or if the socket is gone."""
    try:
        fd = sock.fileno()
    except (AttributeError, OSError):
        return b""
    if fd < 0:
        return b""
    chunks: list[bytes] = []
    size = 0
    while size < limit:
        try:
            data = os.read(fd, min(65536, limit - size))
        except OSError:  # BlockingIOError: nothing more; ECONNRESET after it; EBADF
            break
        if not data:
            break
        chunks.append(data)
        size += len(data)
    return b"".join(chunks)


class KeepLastProtocol(asyncio.StreamReaderProtocol):
    """A :class:`asyncio.StreamReaderProtocol` that, when the connection is lost, first feeds
    its reader what the socket still holds."""

    def __init__(
        self,
        reader: asyncio.StreamReader,
        client_connected_cb: ClientCallback | None = None,
    ) -> None:
        super().__init__(reader, client_connected_cb)
        self._reader_kept = reader
        self._transport_kept: asyncio.BaseTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport_kept = transport
        super().connection_made(transport)

    def connection_lost(self, exc: Exception | None) -> None:
        transport, self._transport_kept = self._transport_kept, None
        if transport is not None and not self._reader_kept.at_eof():
            data = read_unread(transport.get_extra_info("socket"))
            if data:
                self._reader_kept.feed_data(data)
        super().connection_lost(exc)


def _factory(callback: ClientCallback | None, limit: int) -> Callable[[], KeepLastProtocol]:
    return lambda: KeepLastProtocol(asyncio.StreamReader(limit=limit), callback)


async def start_server(
    callback: ClientCallback, host: str, port: int, *, limit: int = 1 << 16
) -> asyncio.Server:
    """:func:`asyncio.start_server`, with :class:`KeepLastProtocol`."""
    loop = asyncio.get_running_loop()
    return await loop.create_server(_factory(callback, limit), host, port)


async def start_unix_server(
    callback: ClientCallback,
    path: str | None = None,
    *,
    sock: socket.socket | None = None,
    limit: int = 1 << 16,
) -> asyncio.Server:
    """:func:`asyncio.start_unix_server` (at ``path``, or on the listening ``sock``), with
    :class:`KeepLastProtocol`."""
    loop = asyncio.get_running_loop()
    return await loop.create_unix_server(_factory(callback, limit), path, sock=sock)


async def open_unix_connection(
    sock: socket.socket, *, limit: int = 1 << 16
) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
    """:func:`asyncio.open_unix_connection` on a connected socket, with
    :class:`KeepLastProtocol`."""
    loop = asyncio.get_running_loop()
    reader = asyncio.StreamReader(limit=limit)
    protocol = KeepLastProtocol(reader)
    transport, _ = await loop.create_unix_connection(lambda: protocol, sock=sock)
    return reader, asyncio.StreamWriter(transport, protocol, reader, loop)
