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

import contextlib
import logging
import math
import select
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rx90tui.clock import Backoff
from rx90tui.drivers.plausible import HandLimits, RejectionReport, StepCheck
from rx90tui.drivers.stream import P1Stream
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.workers import Worker, os_error_words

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

    The protocol has no checksum, so the framer trusts a record only **between two records
    at the right distance**: the twelve bytes just before it were a whole record (a phasing
    byte and eleven others), and the byte just after it is the next record's phasing byte.
    A phasing byte inside a noise burst followed by eleven bytes is a whole "record" too; it
    is never preceded by a whole record, so it is dropped, and so is a record cut short, one
    with stray bytes inside, or the first whole record after any of them (resynchronising).
    In stream mode the Bird sends back to back, so a record is handed out when the next one
    begins: one record period after its last byte. Counters say what was thrown away.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._after_whole = False  # the frame in ``_buf`` began right after a whole record
        self.skipped_bytes = 0  # bytes outside any record (resynchronising)
        #: Frames not handed out: cut short, overrun by stray bytes, or whole but right
        #: after such noise (or the very first one).
        self.dropped_records = 0
        self.records = 0

    @property
    def pending(self) -> bool:
        """A whole record waits for the next phasing byte."""
        return len(self._buf) == RECORD_BYTES

    def feed(self, data: bytes) -> list[bytes]:
        """The records confirmed by ``data`` (see the class docstring)."""
        out: list[bytes] = []
        for b in data:
            if b & PHASING_BIT:
                whole = len(self._buf) == RECORD_BYTES
                if whole and self._after_whole:
                    out.append(bytes(self._buf))
                    self.records += 1
                elif self._buf:
                    self.dropped_records += 1
                self._after_whole = whole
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


@dataclass(frozen=True)
class BirdLimits(HandLimits):
    """What a record may say, for a hand holding the sensor (issue 18): the hand's speed and
    turn rate (:class:`~rx90tui.drivers.plausible.HandLimits`), and ``range_m``, the farthest
    the sensor may be from the transmitter (its range; the words can say up to √3 times more,
    at a corner). Elevation is within ±90° (the Bird's ANGLES format: azimuth and roll ±180°,
    elevation ±90°); ``min_step_s`` (10 ms) is the Bird's default measurement rate, about
    100 Hz.
    """

    range_m: float = 36 * INCH_M

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.range_m) and self.range_m > 0):
            raise ValueError(f"range_m must be a positive number, got {self.range_m!r}")


def orientation(reading: FobReading) -> np.ndarray:
    """The sensor's rotation matrix, ``Rz(azimuth)·Ry(elevation)·Rx(roll)``."""
    ca, sa = math.cos(reading.azimuth_rad), math.sin(reading.azimuth_rad)
    ce, se = math.cos(reading.elevation_rad), math.sin(reading.elevation_rad)
    cr, sr = math.cos(reading.roll_rad), math.sin(reading.roll_rad)
    return np.array(
        [
            [ca * ce, ca * se * sr - sa * cr, ca * se * cr + sa * sr],
            [sa * ce, sa * se * sr + ca * cr, sa * se * cr - ca * sr],
            [-se, ce * sr, ce * cr],
        ]
    )


class PlausibilityCheck:
    """Rejects records a hand on a Bird cannot have made (:class:`BirdLimits`): beyond the
    range, elevation beyond ±90°, or a step from the last accepted record too fast
    (:class:`~rx90tui.drivers.plausible.StepCheck`)."""

    def __init__(self, limits: BirdLimits) -> None:
        self.limits = limits
        self.steps = StepCheck(limits)

    def reset(self) -> None:
        """Forget the reference (the port was re-opened: the hand may be anywhere)."""
        self.steps.reset()

    def check(self, reading: FobReading, t: float) -> str | None:
        """Why ``reading`` (taken at monotonic ``t``, s) is implausible, or None: then it is
        the reference for the next one."""
        distance = math.sqrt(reading.x_m**2 + reading.y_m**2 + reading.z_m**2)
        if distance > self.limits.range_m:
            return (
                f"{distance:.2f} m from the transmitter, beyond its "
                f"{self.limits.range_m:.2f} m range"
            )
        if abs(reading.elevation_rad) > math.pi / 2 + 1e-3:
            return f"elevation {math.degrees(reading.elevation_rad):.0f}° is beyond ±90°"
        position = (reading.x_m, reading.y_m, reading.z_m)
        return self.steps.check(t, position, orientation(reading))


class FobDriver:
    """Reads a Bird on ``device`` and streams its poses through ``stream``.

    The serial port is read on a :class:`~rx90tui.workers.Worker` thread (pyserial has no
    asyncio API); each confirmed record is decoded there, checked for plausibility
    (:class:`PlausibilityCheck`: range, elevation, a hand's speed ``max_speed_m_s`` and turn
    rate ``max_turn_rad_s``), and posted to the loop (bounded); every rejection is counted
    and reported (:class:`RejectionReport`). A port that cannot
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
        max_speed_m_s: float = 3.0,
        max_turn_rad_s: float = 20.0,
        rate_hz: float = 100.0,
    ) -> None:
        if range_in not in RANGES_IN:
            raise ValueError(f"range must be one of {RANGES_IN} inches, got {range_in}")
        # ``rate_hz``: the Bird's measurement rate; each record counts at least one period
        # after the one before it (HandLimits.min_step_s)
        self.limits = BirdLimits(
            max_speed_m_s=max_speed_m_s,
            max_turn_rad_s=max_turn_rad_s,
            min_step_s=1.0 / rate_hz,
            range_m=range_in * INCH_M,
        )
        self.stream = stream
        self.device = device
        self.baud = baud
        self.range_in = range_in
        self.silent_s = silent_s
        self.backoff = Backoff(backoff_initial_s, backoff_max_s)
        self.on_record = on_record  # a bench's hook: called with the monotonic time of the record
        self.log = log or stream.log
        self.framer = RecordFramer()
        self.plausible = PlausibilityCheck(self.limits)
        self.report = RejectionReport(self.log, "record")
        self.bad_records = 0
        self._framing_dropped = 0
        self._last_t = -math.inf  # the time stamp of the last record delivered
        self.opened = 0  # how many times the port was opened
        self.worker = Worker(f"fob {self.device}", self._run)

    async def start(self) -> None:
        self.worker.start()

    async def stop(self) -> None:
        await self.worker.stop()

    # -- the reader thread --------------------------------------------------------------

    def _lost(self, reason: str) -> None:
        self.worker.post(self.stream.device_lost, reason)

    def _run(self, worker: Worker) -> None:
        while not worker.stopping:
            ser = self._open()
            if ser is None:
                worker.pause(self.backoff.next())
                continue
            self.backoff.reset()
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
            self._lost(f"cannot open {self.device}: {os_error_words(exc)}")
            return None
        try:
            ser.write(START_COMMANDS)
        except (serial.SerialException, OSError) as exc:
            self._lost(f"{self.device}: cannot send the start commands: {os_error_words(exc)}")
            ser.close()
            return None
        self.opened += 1
        self.framer = RecordFramer()
        self._framing_dropped = 0
        self.plausible.reset()
        self.log.info(
            "%s open at %d baud 8N1, range %d in; POSITION/ANGLES stream requested",
            self.device,
            self.baud,
            self.range_in,
        )
        return ser

    def _read(self, ser) -> None:
        import serial

        last_record = time.monotonic()
        record_s = RECORD_BYTES * 10 / self.baud  # a record's time on the wire (8N1)
        fd = ser.fileno()
        while not self.worker.stopping:
            try:
                ready, _, _ = select.select([fd], [], [], 0.05)
                data = ser.read(ser.in_waiting or 1) if ready else b""
            except (serial.SerialException, OSError) as exc:
                self._lost(f"{self.device} unplugged or failing: {os_error_words(exc)}")
                return
            now = time.monotonic()
            records = self.framer.feed(data) if data else []
            dropped = self.framer.dropped_records - self._framing_dropped
            if dropped:
                self._framing_dropped = self.framer.dropped_records
                for _ in range(dropped):
                    self.report.reject("framing: cut short, stray bytes, or just after noise", now)
            # Records read together were sent one after the other: each is stamped a wire
            # time of a record before the next, and never at or before the one before it.
            for i, record in enumerate(records):
                last_record = now
                t = max(now - (len(records) - 1 - i) * record_s, self._last_t + 1e-6)
                self._last_t = t
                self._deliver(record, t)
            if now - last_record > self.silent_s:
                self._lost(f"no record from {self.device} for {self.silent_s:g} s (silent Bird)")
                last_record = now  # ask again once a period, not in a tight loop
                try:
                    ser.write(START_COMMANDS)
                except (serial.SerialException, OSError) as exc:
                    self._lost(f"{self.device} unplugged or failing: {os_error_words(exc)}")
                    return

    def _deliver(self, record: bytes, t: float) -> None:
        try:
            reading = decode_record(record, self.range_in)
        except ValueError as exc:  # the framer only passes well-phased records; belt and braces
            self.bad_records += 1
            self.log.debug("record dropped: %s", exc)
            return
        why = self.plausible.check(reading, t)
        if why is not None:
            self.bad_records += 1
            self.report.reject(why, t)
            return
        self.report.tick(t)
        self.worker.post(self._send, reading.pose(t), t)

    def _send(self, sample: PoseSample, t: float) -> None:
        self.stream.send(sample)
        if self.on_record is not None:
            self.on_record(t)

    def _close(self, ser) -> None:
        # A port that failed may refuse even these: nothing more to do about it.
        with contextlib.suppress(Exception):
            if self.worker.stopping:
                ser.write(CMD_POINT)  # leave stream mode: the Bird is left quiet
                ser.flush()
        with contextlib.suppress(Exception):
            ser.close()
