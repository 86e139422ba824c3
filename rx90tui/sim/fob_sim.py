"""A Flock of Birds emulator on a pseudo-terminal: a stand-in Bird for rehearsal and tests.

It parses the commands as a Bird does (``B`` POINT, ``@`` STREAM, ``Y`` POSITION/ANGLES, ``P``
CHANGE VALUE with its parameter number and data bytes, ``L`` HEMISPHERE with its two bytes,
``F``/``G`` RUN/SLEEP), streams POSITION/ANGLES records of a smooth hand motion at ``rate_hz``
in stream mode, and can misbehave on demand: drop a byte, inject a noise burst, go silent,
come back; in its noise mode (``noise_every``, ``fob-sim --noise-every N``) about one record in
N gets a burst of random bytes before it or inside it. ``rx90tui fob-sim`` runs one and prints the pty's path (or keeps a symlink to it).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import random
import threading
import time
import tty
from pathlib import Path

from rx90tui.drivers.fob import (
    PARAM_GROUP_MODE,
    RANGES_IN,
    FobReading,
    encode_record,
)
from rx90tui.sim.site_sim import HandMotion

log = logging.getLogger("rx90tui.fob_sim")

#: Data bytes that follow ``P <parameter>`` for the parameters the emulator knows.
CHANGE_VALUE_DATA_BYTES = {PARAM_GROUP_MODE: 1, 50: 1, 3: 2, 4: 2}
#: Command bytes followed by a fixed number of parameter bytes (``L`` HEMISPHERE: two).
COMMAND_DATA_BYTES = {ord("L"): 2}


class FobEmulator:
    """One Bird on a fresh pseudo-terminal: :attr:`path` is the slave side a driver opens.

    Runs in a thread of its own (it must not share the driver's event loop: a real Bird does
    not). ``motion(t)`` gives the pose at emulator time ``t`` (s); every record streamed is
    kept in :attr:`sent` with the time it was written, so tests can compare.
    """

    def __init__(
        self,
        rate_hz: float = 100.0,
        range_in: int = 36,
        motion: HandMotion | None = None,
        link: str | Path | None = None,
        noise_every: int = 0,
        noise_bytes: int = 20,
        seed: int = 1,
    ) -> None:
        if range_in not in RANGES_IN:
            raise ValueError(f"range must be one of {RANGES_IN} inches")
        self.rate_hz = rate_hz
        self.range_in = range_in
        self.motion = motion or HandMotion(centre_m=(0.3, 0.0, 0.1))
        self.link = Path(link) if link is not None else None
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline: bytes go through untouched
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.path)
            tmp.replace(self.link)
        self.streaming = False
        self.mode = "Y"
        self.group_mode = 0
        self.silent = False
        self.commands: list[str] = []  # what was received, decoded ("P 35 0", "@", …)
        self.unknown = 0
        self.sent: list[tuple[float, FobReading]] = []  # (write time, reading) per record
        self.last_write_t = 0.0
        #: The noise mode: about one record in ``noise_every`` (0: none) gets a burst of
        #: ``noise_bytes`` random bytes, before it or inside it (a record with noise inside is
        #: not in :attr:`sent`: the Bird did not send that).
        self.noise_every = noise_every
        self.noise_bytes = noise_bytes
        self.bursts = 0
        self._rng = random.Random(seed)
        self._cmd = bytearray()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="fob-sim", daemon=True)

    def start(self) -> FobEmulator:
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop and close the pty (to a driver: the device was unplugged)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    # -- misbehaviour on demand -----------------------------------------------------------

    def drop_byte(self) -> None:
        """The next record loses its 5th byte (line noise ate it)."""
        self._drop_next = True

    def noise(self, count: int = 20, seed: int = 1) -> None:
        """Write ``count`` random bytes now (a noise burst), between records or inside one."""
        rng = random.Random(seed)
        self._write(bytes(rng.randrange(256) for _ in range(count)))

    def go_silent(self, silent: bool = True) -> None:
        """Stop (or resume) sending records, as a Bird that hangs."""
        self.silent = silent

    # -- the Bird --------------------------------------------------------------------------

    _drop_next = False

    def reading_at(self, t: float) -> FobReading:
        p = self.motion.at(t)
        return FobReading(p.x, p.y, p.z, p.psi, p.theta, p.phi)

    def _write(self, data: bytes) -> None:
        # Nobody reading (a full buffer): a serial line loses what nobody listens to.
        with contextlib.suppress(OSError):
            os.write(self.master, data)

    def _send_record(self) -> None:
        now = time.monotonic()
        reading = self.reading_at(now - self._t0)
        record = encode_record(reading, self.range_in)
        if self._drop_next:
            self._drop_next = False
            record = record[:4] + record[5:]
        elif self.noise_every and self._rng.randrange(self.noise_every) == 0:
            self.bursts += 1
            burst = self._rng.randbytes(self.noise_bytes)
            if self._rng.random() < 0.5:  # between two records
                record = burst + record
                self.sent.append((now, reading))
            else:  # inside this one
                cut = self._rng.randrange(1, len(record))
                record = record[:cut] + burst + record[cut:]
        else:
            self.sent.append((now, reading))
        self.last_write_t = now
        self._write(record)

    def _handle(self, data: bytes) -> None:
        self._cmd += data
        while self._cmd:
            c = self._cmd[0]
            if c == ord("P"):
                if len(self._cmd) < 2:
                    return
                param = self._cmd[1]
                n = CHANGE_VALUE_DATA_BYTES.get(param)
                if n is None:
                    self.unknown += 1
                    log.warning("fob-sim: CHANGE VALUE of unknown parameter %d", param)
                    del self._cmd[:2]
                    continue
                if len(self._cmd) < 2 + n:
                    return
                values = list(self._cmd[2 : 2 + n])
                if param == PARAM_GROUP_MODE:
                    self.group_mode = values[0]
                self.commands.append(" ".join(["P", str(param), *map(str, values)]))
                del self._cmd[: 2 + n]
            elif c in COMMAND_DATA_BYTES:
                n = COMMAND_DATA_BYTES[c]
                if len(self._cmd) < 1 + n:
                    return
                self.commands.append(" ".join([chr(c), *map(str, self._cmd[1 : 1 + n])]))
                del self._cmd[: 1 + n]
            else:
                del self._cmd[:1]
                ch = chr(c)
                self.commands.append(ch)
                if ch == "@":
                    self.streaming = True
                elif ch == "B":
                    self.streaming = False  # POINT leaves stream mode
                    if not self.silent:
                        self._send_record()
                elif ch in "YZ]VWX\\":
                    self.mode = ch
                elif ch in "FG":
                    pass  # RUN / SLEEP: nothing to emulate
                else:
                    self.unknown += 1
                    log.warning("fob-sim: unknown command byte 0x%02x", c)

    def _run(self) -> None:
        import select

        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            timeout = max(0.0, next_t - time.monotonic())
            try:
                ready, _, _ = select.select([self.master], [], [], timeout)
            except (OSError, ValueError):
                return
            if ready:
                try:
                    data = os.read(self.master, 256)
                except BlockingIOError:
                    data = b""
                except OSError:
                    return
                with self._lock:
                    self._handle(data)
            now = time.monotonic()
            if now >= next_t:
                next_t += period
                if now - next_t > 1.0:
                    next_t = now + period
                if self.streaming and not self.silent and self.mode == "Y":
                    self._send_record()


async def serve_forever(
    rate_hz: float, range_in: int, link: str | None, noise_every: int = 0
) -> None:
    """``rx90tui fob-sim``: one emulated Bird until interrupted; prints its device path."""
    emu = FobEmulator(rate_hz, range_in, link=link, noise_every=noise_every).start()
    where = f"{emu.link} -> {emu.path}" if emu.link else emu.path
    print(where, flush=True)
    log.info("fob-sim: an emulated Bird on %s (%g Hz, range %d in)", where, rate_hz, range_in)
    try:
        await asyncio.Event().wait()
    finally:
        emu.close()
        if emu.link is not None:
            emu.link.unlink(missing_ok=True)
