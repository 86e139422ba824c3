"""The real-time controller's side of ``--robot stream``: the stand-in ``rx90tui stream-sim``.

A TCP server: each client's setpoint lines (seven numbers, the time then six joints, separated
by spaces, commas or semicolons — what the default ``[robot] stream_format`` writes) set the
arm's target; the arm moves toward it no faster than VMAX (at most one VMAX step a tick, as a
servo would), and every ``1/rate_hz`` s the server sends each client the measured joints the
same way (``t q1 … q6``). A bad setpoint line is counted and logged, and ignored.

Joints in ``units`` on the wire; times wall-clock seconds (a stand-in for another machine).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time

import numpy as np

from rx90tui.arm.settings import ArmSettings
from rx90tui.robots.stream import parse_measured

log = logging.getLogger(__name__)


class StreamControllerSim:
    """See the module docstring. ``port`` 0: an ephemeral port (:attr:`bound_port`)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        rate_hz: float = 250.0,
        units: str = "rad",
        arm: ArmSettings | None = None,
    ) -> None:
        self.host, self.port = host, port
        self.rate_hz = rate_hz
        self.units = units
        self.arm = arm or ArmSettings()
        self._vmax = self.arm.vmax_rad_s
        self.q = self.arm.start_pose_rad.copy()
        self.target: np.ndarray | None = None
        self.silent = False  # true: nothing is sent back (a controller that hangs)
        self.setpoints: list[np.ndarray] = []  # every setpoint received (rad)
        self.bad_lines = 0
        self.clients = 0
        self._writers: set[asyncio.StreamWriter] = set()
        self._handlers: set[asyncio.Task] = set()
        self._server: asyncio.Server | None = None
        self._ticker: asyncio.Task | None = None

    @property
    def bound_port(self) -> int:
        assert self._server is not None
        return int(self._server.sockets[0].getsockname()[1])

    async def start(self) -> StreamControllerSim:
        self._server = await asyncio.start_server(self._client, self.host, self.port)
        self._ticker = asyncio.ensure_future(self._tick())
        log.info(
            "stream-sim: real-time controller stand-in on %s:%d, %g Hz, joints in %s",
            self.host,
            self.bound_port,
            self.rate_hz,
            self.units,
        )
        return self

    async def stop(self) -> None:
        if self._ticker is not None:
            self._ticker.cancel()
            await asyncio.gather(self._ticker, return_exceptions=True)
        if self._server is not None:
            self._server.close()  # no new client
        self.drop_clients()
        # each handler ends on its closed connection: wait for them, so that none is left to
        # be cancelled by the loop's end (asyncio logs that as an error)
        if self._handlers:
            await asyncio.wait(set(self._handlers), timeout=5.0)
        if self._server is not None:
            await self._server.wait_closed()

    def drop_clients(self) -> None:
        """The cable pulled: every connection closes."""
        for writer in list(self._writers):
            writer.close()
        self._writers.clear()

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        self.clients += 1
        self._writers.add(writer)
        task = asyncio.current_task()
        if task is not None:
            self._handlers.add(task)
        log.info("stream-sim: client %s connected", peer)
        try:
            while line := await reader.readline():
                try:
                    _, q = parse_measured(line.decode("ascii"), self.units)
                except (ValueError, UnicodeDecodeError) as exc:
                    self.bad_lines += 1
                    log.warning("stream-sim: %s: bad setpoint line ignored: %s", peer, exc)
                    continue
                self.setpoints.append(q)
                self.target = q
        except (OSError, ValueError) as exc:
            log.warning("stream-sim: client %s: %s", peer, exc)
        finally:
            if task is not None:
                self._handlers.discard(task)
            self._writers.discard(writer)
            writer.close()
            log.info("stream-sim: client %s gone", peer)

    async def _tick(self) -> None:
        period = 1.0 / self.rate_hz
        t0 = time.monotonic()
        n = 0
        while True:
            n += 1
            await asyncio.sleep(max(0.0, t0 + n * period - time.monotonic()))
            if self.target is not None:
                step = self._vmax * period
                self.q = self.q + np.clip(self.target - self.q, -step, step)
            if self.silent or not self._writers:
                continue
            q = np.degrees(self.q) if self.units == "deg" else self.q
            line = f"{time.monotonic() - t0:.4f} " + " ".join(f"{v:.6f}" for v in q) + "\n"
            for writer in list(self._writers):
                with contextlib.suppress(OSError, RuntimeError):
                    writer.write(line.encode("ascii"))
