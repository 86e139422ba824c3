"""A request sent just before the client closes is served, even when our write to that
client fails first (rx90tui.net.streams)."""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path

import pytest

from rx90tui.net import streams
from rx90tui.net.linereader import read_lines


async def _lines_after_a_failed_write(reader, writer, go: asyncio.Future) -> list[bytes]:
    await go
    # The client has sent its request and closed, and the loop has not read yet: this
    # write meets the closed peer (EPIPE) and asyncio stops reading the socket at once.
    writer.write(b"telemetry\n")
    seen: list[bytes] = []
    with pytest.raises(ConnectionError):
        async for line in read_lines(reader, 4096):
            seen.append(line)  # type: ignore[arg-type]
    writer.close()
    return seen


async def test_the_last_request_of_a_client_that_closed_is_served_on_a_socket_path(
    tmp_path: Path,
) -> None:
    loop = asyncio.get_running_loop()
    connected: asyncio.Future = loop.create_future()
    go: asyncio.Future = loop.create_future()
    served: asyncio.Future = loop.create_future()

    async def client_connected(reader, writer):
        connected.set_result(None)
        served.set_result(await _lines_after_a_failed_write(reader, writer, go))

    path = str(tmp_path / "s.sock")
    server = await streams.start_unix_server(client_connected, path)
    try:
        client = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        client.setblocking(False)
        await loop.sock_connect(client, path)
        await asyncio.wait_for(connected, 5)
        client.sendall(b"first\nSTOP\npartial")
        client.close()
        go.set_result(None)
        # the two complete lines; never the partial one
        assert await asyncio.wait_for(served, 5) == [b"first\n", b"STOP\n"]
    finally:
        server.close()


async def test_the_last_request_is_served_on_an_adopted_socket() -> None:
    ours, theirs = socket.socketpair()
    reader, writer = await streams.open_unix_connection(ours)
    go = asyncio.get_running_loop().create_future()
    serving = asyncio.create_task(_lines_after_a_failed_write(reader, writer, go))
    await asyncio.sleep(0)
    theirs.sendall(b"STOP\n")
    theirs.close()
    go.set_result(None)
    assert await asyncio.wait_for(serving, 5) == [b"STOP\n"]


def test_what_a_lost_socket_holds_is_bounded() -> None:
    ours, theirs = socket.socketpair()
    ours.setblocking(False)
    theirs.sendall(b"x" * 5000)
    assert streams.read_unread(ours, limit=1000) == b"x" * 1000
    assert len(streams.read_unread(ours)) == 4000
    assert streams.read_unread(ours) == b""  # nothing more, and no error
    ours.close()
    assert streams.read_unread(ours) == b""  # a closed socket: nothing, no error
    theirs.close()
