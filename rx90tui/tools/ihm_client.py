"""``rx90tui ihm``: a small legacy IHM client for scripts, which tells the truth.

Sends each line given on the command line, in order, and prints the reply to each ``1000``
(telemetry lines, which may arrive first, are skipped). A ``10``/``100``/``10000`` line has no
reply in the legacy protocol, so after the last line the client asks ``1000`` once more, quietly:
its answer proves the daemon read every line before it. A connection refused, closed or reset
by the daemon (an allow-list, a connection limit, the daemon going away), or no answer within
``wait_s``, is one line on stderr and a non-zero exit status — never a traceback, and never a
success for lines the daemon did not take.

Exit status: 0 every line was taken, 1 the daemon refused, closed or did not answer,
2 nothing listens there.
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
from typing import TextIO

TELEMETRY_PREFIX = "TM "
STATE_QUERY = "1000"


class LinkFailed(Exception):
    """The daemon refused, closed or did not answer: the message says which."""


def is_state_query(line: str) -> bool:
    return line.split() == [STATE_QUERY]


async def _reply(reader: asyncio.StreamReader, wait_s: float, what: str) -> str:
    """The next line that is not telemetry; raises LinkFailed."""
    try:
        async with asyncio.timeout(wait_s):
            while True:
                raw = await reader.readline()
                if not raw:
                    raise LinkFailed(f"the daemon closed the connection before the reply to {what}")
                text = raw.decode("ascii", "replace").rstrip("\r\n")
                if not text.startswith(TELEMETRY_PREFIX):
                    return text
    except TimeoutError:
        raise LinkFailed(f"no reply to {what} within {wait_s:g} s") from None
    except ConnectionError as exc:
        raise LinkFailed(
            f"the daemon reset the connection before the reply to {what} ({exc})"
        ) from None


async def run_ihm(
    host: str, port: int, lines: list[str], wait_s: float = 3.0, out: TextIO = sys.stdout
) -> int:
    """Send ``lines`` to the IHM port at ``host:port``; see the module docstring."""
    prog = "rx90tui ihm"
    try:
        async with asyncio.timeout(wait_s):
            reader, writer = await asyncio.open_connection(host, port)
    except TimeoutError:
        print(
            f"{prog}: cannot connect to {host}:{port}: no answer within {wait_s:g} s",
            file=sys.stderr,
        )
        return 2
    except OSError as exc:
        print(f"{prog}: cannot connect to {host}:{port}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    sent = 0
    try:
        for line in lines:
            writer.write(line.rstrip("\n").encode("ascii", "replace") + b"\n")
            await writer.drain()
            sent += 1
            if is_state_query(line):
                print(await _reply(reader, wait_s, repr(line)), file=out)
        if not lines or not is_state_query(lines[-1]):
            writer.write(STATE_QUERY.encode("ascii") + b"\n")
            await writer.drain()
            await _reply(reader, wait_s, "the confirming 1000")
    except LinkFailed as exc:
        print(f"{prog}: {exc}; {_unconfirmed(lines, sent)}", file=sys.stderr)
        return 1
    except ConnectionError as exc:
        print(
            f"{prog}: the daemon closed the connection ({exc}); {_unconfirmed(lines, sent)}",
            file=sys.stderr,
        )
        return 1
    finally:
        writer.close()
        with contextlib.suppress(ConnectionError, OSError):
            await writer.wait_closed()
    return 0


def _unconfirmed(lines: list[str], sent: int) -> str:
    n = len(lines)
    if n == 1:
        return f"the line {lines[0]!r} may not have been applied (see the daemon's log)"
    return (
        f"{n} lines sent, none confirmed applied (see the daemon's log)" if sent else "nothing sent"
    )
