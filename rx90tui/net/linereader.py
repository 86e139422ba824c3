"""Reading bounded lines from an asyncio stream.

A peer that sends 10 MB without a newline must not make the daemon buffer 10 MB: past
``max_bytes`` the rest of that line is discarded as it arrives, and the line is reported once
as too long; the connection stays up and the next line is read normally.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncGenerator, AsyncIterator, Callable
from typing import TypeVar

from rx90tui.protocols.errors import BadLine
from rx90tui.protocols.lines import decode_line

T = TypeVar("T")

TOO_LONG = object()  # marker yielded for a line longer than the limit
YIELD_EVERY = 32  # lines handled before letting the event loop run other tasks


async def read_lines(
    reader: asyncio.StreamReader, max_bytes: int = 4096, chunk: int = 65536
) -> AsyncGenerator[bytes | object, None]:
    """Yield each complete line (with its ``\\n``), or :data:`TOO_LONG` for an overlong one.

    A last line without ``\\n`` at EOF is dropped: the peer disconnected mid-line, and a
    partial line is never applied.
    """
    buffer = bytearray()
    discarding = False
    reset: ConnectionError | None = None
    while True:
        if reset is not None:
            raise reset
        try:
            data = await reader.read(chunk)
        except ConnectionError as exc:
            # The peer closed with our data unread, so its kernel reset the connection (read:
            # ECONNRESET), or our next write to it failed first (EPIPE, set on the reader as
            # BrokenPipeError); what it sent before is still in the reader's buffer, which
            # asyncio's read() leaves there when it raises. Its last lines (a request, a
            # STOP) are still served.
            reset = exc
            data = bytes(getattr(reader, "_buffer", b""))
            if not data:
                raise
        if not data:
            return
        start = 0
        lines = 0
        while True:
            lines += 1
            if lines % YIELD_EVERY == 0:
                await asyncio.sleep(0)  # a fast sender must not starve the control loop
            nl = data.find(b"\n", start)
            if nl < 0:
                if not discarding:
                    buffer += data[start:]
                    if len(buffer) > max_bytes:
                        buffer.clear()
                        discarding = True
                        yield TOO_LONG
                break
            if discarding:
                discarding = False
            else:
                buffer += data[start : nl + 1]
                if len(buffer) > max_bytes + 2:  # allow for "\r\n"
                    yield TOO_LONG
                else:
                    yield bytes(buffer)
                buffer.clear()
            start = nl + 1


async def parsed_lines(
    reader: asyncio.StreamReader,
    parse: Callable[[str], T],
    reject: Callable[[str, bytes], None],
    max_bytes: int,
) -> AsyncIterator[tuple[bytes, T]]:
    """Each line of ``reader`` with what ``parse`` made of its text. A line too long, not
    ASCII, or refused by ``parse`` (:class:`BadLine`) goes to ``reject(reason, raw)`` and is
    skipped: bad input is reported, the connection kept."""
    async for raw in read_lines(reader, max_bytes):
        if raw is TOO_LONG:
            reject(f"line longer than {max_bytes} bytes", b"")
            continue
        assert isinstance(raw, bytes)
        try:
            value = parse(decode_line(raw))
        except BadLine as exc:
            reject(exc.reason, raw)
            continue
        yield raw, value
