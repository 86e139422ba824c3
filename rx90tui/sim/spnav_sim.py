"""A spacenavd stand-in: a UNIX socket speaking spacenavd's protocol v0 (32-byte events).

Every client gets every event. :meth:`SpnavServer.send` sends one (tests script the puck);
``rx90tui spnav-sim --socket PATH`` sends a slow, gentle deflection cycle at 60 Hz, with the
puck released (all zeros, then nothing) between pushes, as spacenavd does.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from pathlib import Path

from rx90tui.drivers.spacemouse import Button, Motion, encode_spnav_event

log = logging.getLogger("rx90tui.spnav_sim")


class SpnavServer:
    """A spacenavd socket at ``path``; :attr:`received` counts bytes clients wrote (v0
    clients write none)."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        self.writers: list[asyncio.StreamWriter] = []
        self.received = 0
        self.connections = 0
        self._server: asyncio.AbstractServer | None = None

    async def start(self) -> SpnavServer:
        with contextlib.suppress(FileNotFoundError):
            Path(self.path).unlink()
        self._server = await asyncio.start_unix_server(self._accept, self.path)
        return self

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.connections += 1
        self.writers.append(writer)
        try:
            while data := await reader.read(64):
                self.received += len(data)
        finally:
            if writer in self.writers:
                self.writers.remove(writer)

    def send(self, event: Motion | Button, period_ms: int = 16) -> None:
        data = encode_spnav_event(event, period_ms)
        for w in self.writers:
            w.write(data)

    async def close(self) -> None:
        """Stop (to a driver: spacenavd went away)."""
        for w in list(self.writers):
            w.close()
        self.writers.clear()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        with contextlib.suppress(FileNotFoundError):
            Path(self.path).unlink()


#: The stand-in's events per second (spacenavd sends about that while the puck moves).
EVENT_RATE_HZ = 60.0


def stand_in_axes(t: float) -> tuple[int, int, int, int, int, int] | None:
    """What ``rx90tui spnav-sim`` sends at ``t`` s from its start (None: nothing, the puck at
    rest): x, y, then a twist about z, each pushed for 1.5 s and released for 0.5 s; one
    round of pushes one way, the next the other way, so the pose comes back to its start
    every 12 s (pushed one way only, it saturated at the box edge: issue 18)."""
    phase, within = divmod(t, 2.0)
    axis = (0, 1, 5)[int(phase) % 3]
    sign = 1 if int(phase) // 3 % 2 == 0 else -1
    axes = [0] * 6
    if within < 1.5:
        axes[axis] = sign * round(200 * math.sin(math.pi * within / 1.5))
    elif within >= 1.5 + 1 / EVENT_RATE_HZ:
        return None  # released: one zero event, then quiet as spacenavd is
    return tuple(axes)  # type: ignore[return-value]


async def serve_forever(path: str) -> None:
    """``rx90tui spnav-sim``: the pushes of :func:`stand_in_axes`, forever."""
    server = await SpnavServer(path).start()
    log.info("spnav-sim: spacenavd stand-in on %s", path)
    t0 = time.monotonic()
    try:
        while True:
            await asyncio.sleep(1 / EVENT_RATE_HZ)
            axes = stand_in_axes(time.monotonic() - t0)
            if axes is not None:
                server.send(Motion(axes))
    finally:
        await server.close()
