"""The Flock of Birds driver: an Ascension Bird on RS-232, served as a P1 master site.

Facts from VRPN ``vrpn_Flock.C`` (repository vrpn/vrpn) and cgkit's ``fob.py`` (docs/trackers.md,
"Flock of Birds"):

- 8N1; the Bird is **held in reset while RTS is asserted**, so RTS (and DTR) are set low on the
  ``Serial`` object before it is opened;
- commands are single bytes, some followed by parameter bytes: ``Y`` POSITION/ANGLES, ``@``
  STREAM, ``B`` POINT (one record; it also leaves stream mode), ``P`` CHANGE VALUE + parameter
  number + data (``P 35 0``: group mode off, so records carry no address byte: one bird);
- a POSITION/ANGLES record is 12 bytes, six words X Y Z (position) then Z Y X (azimuth,
  elevation, roll); the **phasing bit** 0x80 is set on the record's first byte only; a word
  is LSB then MSB, value = int16 of ``(MSB << 9) | ((LSB & 0x7F) << 2)``; positions scale by
  range/32768 inches, angles by 180°/32768.

The first half of this module is pure (decoding, encoding, framing); :class:`FobDriver` reads
the port in a thread and hands complete records to the event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from rx90tui.drivers.stream import P1Stream
from rx90tui.protocols.p1_site import PoseSample

CMD_POINT = b"B"
CMD_STREAM = b"@"
CMD_POSITION_ANGLES = b"Y"
CMD_CHANGE_VALUE = b"P"
#: CHANGE VALUE parameter 35 (FBB group mode); data 0 turns it off: no address byte.
PARAM_GROUP_MODE = 35

RECORD_BYTES = 12
PHASING_BIT = 0x80
#: The transmitter ranges, inches: standard, the 72-inch option, the Extended Range Transmitter.
RANGES_IN = (36, 72, 144)
INCH_M = 0.0254

#: What the driver sends at start: leave stream mode, one bird (group mode off),
#: POSITION/ANGLES records, stream.
START_COMMANDS = CMD_POINT + CMD_CHANGE_VALUE + bytes([PARAM_GROUP_MODE, 0]) + b"Y@"


@dataclass(frozen=True)
class FobReading:
    """One POSITION/ANGLES record, converted: position (m) of the sensor in the transmitter's
    frame; azimuth (about z), elevation (about y), roll (about x), radians."""

    x_m: float
    y_m: float
    z_m: float
    azimuth_rad: float
    elevation_rad: float
    roll_rad: float

    def pose(self, site_time_s: float) -> PoseSample:
        """The P1 sample: the Bird's Z-Y-X angles are P1's ``R = Rz(psi)·Ry(theta)·Rx(phi)``
        with ``psi`` = azimuth, ``theta`` = elevation, ``phi`` = roll."""
        return PoseSample(
            site_time_s,
            self.x_m,
            self.y_m,
            self.z_m,
            self.roll_rad,
            self.elevation_rad,
            self.azimuth_rad,
        )


def decode_word(lsb: int, msb: int) -> int:
    """One Bird word: int16 of ``(MSB << 9) | ((LSB & 0x7F) << 2)`` (the low 2 bits are 0)."""
    raw = ((msb << 9) | ((lsb & 0x7F) << 2)) & 0xFFFF
    return raw - 0x10000 if raw & 0x8000 else raw


def encode_word(value: int) -> tuple[int, int]:
    """The (LSB, MSB) bytes of a word (an emulator's side); ``value`` an int16, whose two low
    bits are lost as on the wire. Neither byte has the phasing bit."""
    raw = value & 0xFFFF
    return (raw >> 2) & 0x7F, (raw >> 9) & 0x7F


def decode_record(record: bytes, range_in: int = 36) -> FobReading:
    """A 12-byte POSITION/ANGLES record → :class:`FobReading`. Raises ValueError for a record
    of another length, or whose phasing bits are wrong (first byte set, the others clear)."""
    if len(record) != RECORD_BYTES:
        raise ValueError(f"a POSITION/ANGLES record is {RECORD_BYTES} bytes, got {len(record)}")
    if not record[0] & PHASING_BIT or any(b & PHASING_BIT for b in record[1:]):
        raise ValueError("phasing bits out of place")
    words = [decode_word(record[i], record[i + 1]) for i in range(0, RECORD_BYTES, 2)]
    pos = range_in * INCH_M / 32768.0
    ang = math.pi / 32768.0
    return FobReading(
        words[0] * pos,
        words[1] * pos,
        words[2] * pos,
        words[3] * ang,
        words[4] * ang,
        words[5] * ang,
    )


def encode_record(reading: FobReading, range_in: int = 36) -> bytes:
    """The record a Bird would send for ``reading`` (the emulator's side; values outside the
    range are clipped, as the Bird saturates)."""
    pos = 32768.0 / (range_in * INCH_M)
    ang = 32768.0 / math.pi
    values = (
        reading.x_m * pos,
        reading.y_m * pos,
        reading.z_m * pos,
        reading.azimuth_rad * ang,
        reading.elevation_rad * ang,
        reading.roll_rad * ang,
    )
    out = bytearray()
    for v in values:
        lsb, msb = encode_word(max(-32768, min(32764, round(v / 4) * 4)))
        out += bytes((lsb, msb))
    out[0] |= PHASING_BIT
    return bytes(out)


def resolution(range_in: int) -> tuple[float, float]:
    """The protocol's resolution: one step of position (m) and of angle (rad)."""
    return 4 * range_in * INCH_M / 32768.0, 4 * math.pi / 32768.0


class RecordFramer:
    """Cuts the byte stream into records, resynchronising on the phasing bit.

    A complete record is only handed out once it is **confirmed**: the next byte is a phasing
    byte (the next record begins), or the line stays quiet (:meth:`quiet`, the reader's
    settle time). Noise inserted in the middle of a record would otherwise complete a
    12-byte "record" of mixed bytes that decodes to a wrong pose; here it is followed by a
    non-phasing byte and dropped. Bytes outside a record are skipped; a record cut short by a
    phasing byte is dropped. Counters say what was thrown away.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.skipped_bytes = 0  # bytes outside any record (resynchronising)
        self.dropped_records = 0  # records cut short, or overrun by stray bytes
        self.records = 0

    @property
    def pending(self) -> bool:
        """A complete record waits for its confirmation."""
        return len(self._buf) == RECORD_BYTES

    def feed(self, data: bytes) -> list[bytes]:
        """The confirmed records completed by ``data``."""
        out: list[bytes] = []
        for b in data:
            if b & PHASING_BIT:
                if len(self._buf) == RECORD_BYTES:
                    out.append(bytes(self._buf))
                    self.records += 1
                elif self._buf:
                    self.dropped_records += 1
                self._buf = bytearray((b,))
            elif not self._buf:
                self.skipped_bytes += 1
            elif len(self._buf) == RECORD_BYTES:
                # A 13th byte: the "record" held bytes that were not the Bird's.
                self.dropped_records += 1
                self.skipped_bytes += 1
                self._buf.clear()
            else:
                self._buf.append(b)
        return out

    def quiet(self) -> bytes | None:
        """The line was quiet for the settle time: a complete pending record is confirmed."""
        if len(self._buf) == RECORD_BYTES:
            record = bytes(self._buf)
            self._buf.clear()
            self.records += 1
            return record
        return None


def settle_s(baud: int) -> float:
    """How long the line must stay quiet after a record's last byte to confirm it (s): four
    byte times (10 bits each), at least 2 ms (a USB adapter delivers bytes in bursts)."""
    return max(0.002, 4 * 10 / baud)


class FobDriver:
    """Reads a Bird on ``device`` and streams its poses through ``stream``.

    The serial port is read in a thread (pyserial has no asyncio API); each confirmed record
    is decoded there and handed to the loop with ``call_soon_threadsafe``. A port that cannot
    be opened (missing, busy, no permission) or fails (unplugged) is reported through
    :meth:`P1Stream.device_lost` and re-opened with backoff; a Bird that sends no record for
    ``silent_s`` is reported and sent its start commands again (a power-cycled Bird comes up
    in POINT mode). On :meth:`stop` the Bird is told ``B`` (leave stream mode).
    """

    def __init__(
        self,
        stream: P1Stream,
        device: str,
        *,
        baud: int = 115200,
        range_in: int = 36,
        silent_s: float = 1.0,
        backoff_initial_s: float = 0.2,
        backoff_max_s: float = 5.0,
        on_record: Callable[[float], None] | None = None,
        log: logging.Logger | None = None,
    ) -> None:
        if range_in not in RANGES_IN:
            raise ValueError(f"range must be one of {RANGES_IN} inches, got {range_in}")
        self.stream = stream
        self.device = device
        self.baud = baud
        self.range_in = range_in
        self.silent_s = silent_s
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.on_record = on_record  # a bench's hook: called with the monotonic time of the record
        self.log = log or stream.log
        self.framer = RecordFramer()
        self.bad_records = 0
        self.opened = 0  # how many times the port was opened
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._serial = None

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._thread = threading.Thread(target=self._run, name=f"fob {self.device}", daemon=True)
        self._thread.start()

    async def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, 5.0)

    # -- the reader thread --------------------------------------------------------------

    def _lost(self, reason: str) -> None:
        assert self._loop is not None
        self._loop.call_soon_threadsafe(self.stream.device_lost, reason)

    def _run(self) -> None:
        backoff = self.backoff_initial_s
        while not self._stop.is_set():
            ser = self._open()
            if ser is None:
                self._stop.wait(backoff)
                backoff = min(self.backoff_max_s, backoff * 2)
                continue
            backoff = self.backoff_initial_s
            try:
                self._read(ser)
            finally:
                self._close(ser)

    def _open(self):  # -> serial.Serial | None
        import serial  # pyserial, imported here: only the FoB driver needs it

        ser = serial.Serial()
        ser.port = self.device
        ser.baudrate = self.baud
        ser.bytesize, ser.parity, ser.stopbits = 8, "N", 1
        ser.timeout = 0
        ser.exclusive = True  # a port another program holds is refused ("busy"), not shared
        # RTS holds the Bird in reset: low before open (pyserial would assert it on open;
        # it ignores ENOTTY itself when the port is a pseudo-terminal).
        ser.rts = False
        ser.dtr = False
        try:
            ser.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            self._lost(f"cannot open {self.device}: {_why(exc)}")
            return None
        try:
            ser.write(START_COMMANDS)
        except (serial.SerialException, OSError) as exc:
            self._lost(f"{self.device}: cannot send the start commands: {_why(exc)}")
            ser.close()
            return None
        self.opened += 1
        self.framer = RecordFramer()
        self.log.info(
            "%s open at %d baud 8N1, range %d in; POSITION/ANGLES stream requested",
            self.device,
            self.baud,
            self.range_in,
        )
        return ser

    def _read(self, ser) -> None:
        import serial

        settle = settle_s(self.baud)
        last_record = time.monotonic()
        fd = ser.fileno()
        while not self._stop.is_set():
            wait = settle if self.framer.pending else 0.05
            try:
                ready, _, _ = select.select([fd], [], [], wait)
                data = ser.read(ser.in_waiting or 1) if ready else b""
            except (serial.SerialException, OSError) as exc:
                self._lost(f"{self.device} unplugged or failing: {_why(exc)}")
                return
            now = time.monotonic()
            records = self.framer.feed(data) if data else []
            if not data:
                record = self.framer.quiet()
                if record is not None:
                    records.append(record)
            for record in records:
                last_record = now
                self._deliver(record, now)
            if now - last_record > self.silent_s:
                self._lost(f"no record from {self.device} for {self.silent_s:g} s (silent Bird)")
                last_record = now  # ask again once a period, not in a tight loop
                try:
                    ser.write(START_COMMANDS)
                except (serial.SerialException, OSError) as exc:
                    self._lost(f"{self.device} unplugged or failing: {_why(exc)}")
                    return

    def _deliver(self, record: bytes, t: float) -> None:
        try:
            reading = decode_record(record, self.range_in)
        except ValueError as exc:  # the framer only passes well-phased records; belt and braces
            self.bad_records += 1
            self.log.debug("record dropped: %s", exc)
            return
        assert self._loop is not None
        self._loop.call_soon_threadsafe(self._send, reading.pose(t), t)

    def _send(self, sample: PoseSample, t: float) -> None:
        self.stream.send(sample)
        if self.on_record is not None:
            self.on_record(t)

    def _close(self, ser) -> None:
        # A port that failed may refuse even these: nothing more to do about it.
        with contextlib.suppress(Exception):
            if self._stop.is_set():
                ser.write(CMD_POINT)  # leave stream mode: the Bird is left quiet
                ser.flush()
        with contextlib.suppress(Exception):
            ser.close()


def _why(exc: BaseException) -> str:
    """A short reason for a port error, naming the usual causes."""
    text = str(exc)
    errno_ = getattr(exc, "errno", None)
    if errno_ == 2 or "No such file" in text:
        return f"no such device ({text})"
    if errno_ == 13 or "Permission denied" in text:
        return f"permission denied (add yourself to the 'dialout' group) ({text})"
    if errno_ == 11 or "exclusively lock" in text or "Resource temporarily unavailable" in text:
        return f"busy: another program holds the port ({text})"
    return text
