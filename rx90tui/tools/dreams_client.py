"""``rx90tui dreams``: a stand-in DREAMS display that connects and prints telemetry lines.

By default it is a script's tool: it exits 0 after ``count`` lines, and 1 with one line on
stderr when the daemon refuses or closes the connection, or when no line arrives within
``wait_s`` (not connected, or ``DREAMS_Telem`` off). With ``reconnect`` it behaves as a
display left running: it reconnects every ``retry_s`` and says so once per outage.
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
from typing import TextIO

PROG = "rx90tui dreams"


class _Closed(Exception):
    pass


async def run_dreams(
    host: str,
    port: int,
    count: int | None = None,
    out: TextIO = sys.stdout,
    *,
    wait_s: float = 5.0,
    reconnect: bool = False,
    retry_s: float = 1.0,
) -> int:
    """Print telemetry lines from ``host:port``; see the module docstring for the exit status."""
    printed = 0
    outage: str | None = None
    while True:
        try:
            async with asyncio.timeout(wait_s):
                reader, writer = await asyncio.open_connection(host, port)
        except (TimeoutError, OSError) as exc:
            why = (
                f"no answer within {wait_s:g} s"
                if isinstance(exc, TimeoutError)
                else (exc.strerror or str(exc))
            )
            message = f"{PROG}: cannot connect to {host}:{port}: {why}"
            if not reconnect:
                print(message, file=sys.stderr)
                return 1
            if outage != message:
                print(f"{message}; retrying every {retry_s:g} s", file=sys.stderr)
                outage = message
            await asyncio.sleep(retry_s)
            continue
        outage = None
        try:
            while True:
                try:
                    async with asyncio.timeout(wait_s):
                        line = await reader.readline()
                except TimeoutError:
                    print(
                        f"{PROG}: no telemetry line within {wait_s:g} s from {host}:{port} "
                        "(is DREAMS_Telem on?)",
                        file=sys.stderr,
                    )
                    if not reconnect:
                        return 1
                    continue
                if not line:
                    raise _Closed
                out.write(line.decode("ascii", "replace"))
                out.flush()
                printed += 1
                if count is not None and printed >= count:
                    return 0
        except (_Closed, ConnectionError):
            message = f"{PROG}: the daemon closed the connection after {printed} lines"
            if not reconnect:
                print(message, file=sys.stderr)
                return 1
            print(f"{message}; reconnecting", file=sys.stderr)
        finally:
            writer.close()
            with contextlib.suppress(ConnectionError, OSError):
                await writer.wait_closed()
        await asyncio.sleep(retry_s)
