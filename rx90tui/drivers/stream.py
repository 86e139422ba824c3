"""The serving side of every master-site driver: P1 lines to every client, a save file, and
the device's health said once per change.

A driver reads its device (in a thread or on the loop's reader, never blocking the loop),
turns each reading into a :class:`~rx90tui.protocols.p1_site.PoseSample` and calls
:meth:`P1Stream.send`; when the device misbehaves it calls :meth:`P1Stream.device_lost` with
the reason, and :meth:`P1Stream.device_ok` when it is back. Nothing is streamed while the device
is lost: a client's watchdog (SPEC §5) then holds the arm, and the driver keeps running.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import TextIO

from rx90tui.net.broadcast import LineBroadcaster
from rx90tui.protocols.p1_site import PoseSample, format_pose_line

#: A lost device's reason is logged once, then again at most this often (s) while it lasts.
LOST_REPEAT_S = 30.0


class P1Stream:
    """A P1 server on ``host:port`` (port 0: any free port, :attr:`bound_port`).

    ``name`` names the driver in the log (``"fob"``, ``"spacemouse"``, ``"optotrak"``).
    ``save``: a file that receives every line streamed, as sent (the original Optotrak server
    saved its measurements to the file named on its command line); it is created (an existing
    file is refused: a recording is never overwritten) and flushed on every line.
    """

    def __init__(
        self,
        name: str,
        host: str,
        port: int,
        *,
        save: str | Path | None = None,
        log: logging.Logger | None = None,
    ) -> None:
        self.name = name
        self.log = log or logging.getLogger(f"rx90tui.drivers.{name}")
        self.server = LineBroadcaster(name, host, port, self.log)
        self.save_path = Path(save) if save is not None else None
        self._save: TextIO | None = None
        self.sent = 0  # samples streamed
        self.deliveries = 0  # sample × client deliveries
        self.lost: str | None = None  # why the device is lost (None: it is fine)
        self._lost_logged_at = -float("inf")
        self.lost_episodes = 0

    @property
    def bound_port(self) -> int:
        return self.server.bound_port

    async def start(self) -> None:
        """Listen; open the save file. Raises OSError (port in use, file exists)."""
        if self.save_path is not None:
            self._save = open(self.save_path, "x", encoding="ascii")  # noqa: SIM115 (closed in stop)
        try:
            await self.server.listen()
        except OSError:
            self._close_save()
            raise
        # the logger is named after the driver (rx90tui.drivers.NAME): no prefix in the text
        self.log.info("serving P1 on %s:%d", self.server.host, self.bound_port)

    def send(self, sample: PoseSample) -> int:
        """Stream one sample to every client (and the save file); returns the deliveries.

        Raises ValueError for a sample with a non-finite value (never sent).
        """
        line = format_pose_line(sample)
        if self.lost is not None:
            self.device_ok()
        delivered = self.server.send(line.encode("ascii"))
        self.sent += 1
        self.deliveries += delivered
        if self._save is not None:
            self._save.write(line)
            self._save.flush()
        return delivered

    def device_lost(self, reason: str) -> None:
        """The device gives nothing usable (unplugged, silent, garbled, body not visible):
        WARNING once with ``reason``, again when the reason changes or every
        :data:`LOST_REPEAT_S` while it lasts."""
        now = time.monotonic()
        if reason != self.lost:
            if self.lost is None:
                self.lost_episodes += 1
            self.lost = reason
            self._lost_logged_at = now
            self.log.warning("%s; nothing is streamed until it is back", reason)
        elif now - self._lost_logged_at >= LOST_REPEAT_S:
            self._lost_logged_at = now
            self.log.warning("still: %s", reason)

    def device_ok(self) -> None:
        """The device is back (called by :meth:`send` too)."""
        if self.lost is not None:
            # an Optotrak's body seen again is not a device that came back (issue 18)
            back = "body visible again" if self.lost.startswith("body lost") else "device back"
            self.log.info("%s (was: %s); streaming", back, self.lost)
            self.lost = None

    async def stop(self) -> None:
        await self.server.close()
        self._close_save()

    def _close_save(self) -> None:
        if self._save is not None:
            self._save.close()
            self._save = None
