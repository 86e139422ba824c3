"""The 3D mouse driver: a puck's deflection, from spacenavd or the kernel's input device,
integrated into a bounded hand pose and served as a P1 master site at a steady rate.

Sources (docs/trackers.md, "3D mouse"):

- **spacenavd** (``FreeSpacenav/spacenavd`` ``src/proto_unix.c``, ``src/event.h``; libspnav
  ``spnav.c``): a UNIX stream socket (``/var/run/spnav.sock``) sending events of 8 native
  int32: motion ``0, x, y, z, rx, ry, rz, period_ms``, button press ``1, n, …``, release
  ``2, n, …``. Protocol v0: the client writes nothing (4 bytes written are read as a float
  sensitivity; the v1 handshake races with the events).
- **evdev** (Linux ``<linux/input.h>``): ``struct input_event`` = ``struct timeval`` (two
  native longs), ``u16 type``, ``u16 code``, ``s32 value``; ``EV_SYN`` = 0 ends a report,
  ``EV_KEY`` = 1 (buttons ``BTN_0`` = 0x100 …), ``EV_REL`` = 2 / ``EV_ABS`` = 3 with codes 0..5
  for x, y, z, rx, ry, rz.

The puck gives a deflection (about ±350 at full), not a pose: :class:`PuckIntegrator` turns it
into velocities (gains at full deflection, a dead zone, an axis map) and integrates them into a
pose kept inside a box around its start.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import select
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from rx90tui.clock import Backoff, Clock, MonotonicClock
from rx90tui.drivers.plausible import RejectionReport
from rx90tui.drivers.stream import P1Stream
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.workers import Worker, os_error_words

DEFAULT_SPNAV_SOCKET = "/var/run/spnav.sock"

SPNAV_EVENT = struct.Struct("=8i")
SPNAV_MOTION, SPNAV_PRESS, SPNAV_RELEASE = 0, 1, 2

INPUT_EVENT = struct.Struct("@llHHi")  # struct input_event: timeval, type, code, value
#: Seconds an evdev read waits at most, so that the reader sees a stop at once.
EVDEV_SLICE_S = 0.05
EV_SYN, EV_KEY, EV_REL, EV_ABS = 0, 1, 2, 3
BTN_0 = 0x100
AXES = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class Motion:
    """The puck's deflection on its six axes (device units, about ±350 at full)."""

    axes: tuple[int, int, int, int, int, int]


@dataclass(frozen=True)
class Button:
    """Button ``number`` (0-based) pressed or released."""

    number: int
    pressed: bool


def decode_spnav_event(data: bytes) -> Motion | Button:
    """One 32-byte spacenavd event. Raises ValueError for another size or an unknown type."""
    if len(data) != SPNAV_EVENT.size:
        raise ValueError(f"a spacenavd event is {SPNAV_EVENT.size} bytes, got {len(data)}")
    kind, *values = SPNAV_EVENT.unpack(data)
    if kind == SPNAV_MOTION:
        return Motion(tuple(values[:6]))  # type: ignore[arg-type]
    if kind in (SPNAV_PRESS, SPNAV_RELEASE):
        return Button(values[0], kind == SPNAV_PRESS)
    raise ValueError(f"unknown spacenavd event type {kind}")


def encode_spnav_event(event: Motion | Button, period_ms: int = 16) -> bytes:
    """The bytes spacenavd sends for ``event`` (an emulator's side)."""
    if isinstance(event, Motion):
        return SPNAV_EVENT.pack(SPNAV_MOTION, *event.axes, period_ms)
    kind = SPNAV_PRESS if event.pressed else SPNAV_RELEASE
    return SPNAV_EVENT.pack(kind, event.number, 0, 0, 0, 0, 0, 0)


class EvdevDecoder:
    """Turns ``input_event`` records into :class:`Motion` (at each ``EV_SYN``) and
    :class:`Button` events. An axis not in a report keeps its last value."""

    def __init__(self) -> None:
        self.axes = [0] * 6
        self._changed = False
        self._buf = b""
        self.ignored = 0  # events of other types or codes

    def feed(self, data: bytes) -> list[Motion | Button]:
        self._buf += data
        out: list[Motion | Button] = []
        n = len(self._buf) // INPUT_EVENT.size * INPUT_EVENT.size
        for _sec, _usec, kind, code, value in INPUT_EVENT.iter_unpack(self._buf[:n]):
            if kind in (EV_REL, EV_ABS) and code < 6:
                self.axes[code] = value
                self._changed = True
            elif kind == EV_KEY and code >= BTN_0:
                if value in (0, 1):  # 2 is auto-repeat
                    out.append(Button(code - BTN_0, value == 1))
            elif kind == EV_SYN:
                if self._changed:
                    out.append(Motion(tuple(self.axes)))  # type: ignore[arg-type]
                    self._changed = False
            else:
                self.ignored += 1
        self._buf = self._buf[n:]
        return out


def encode_input_event(kind: int, code: int, value: int, t: float = 0.0) -> bytes:
    """One ``struct input_event`` (an emulator's side)."""
    return INPUT_EVENT.pack(int(t), int((t % 1) * 1e6), kind, code, value)


def parse_axis_map(text: str) -> tuple[tuple[int, float], ...]:
    """``"x,y,z,rx,ry,rz"`` (the default) → for each pose axis x y z phi theta psi, the puck
    axis it follows and its sign: ``"-y,x,z,rx,ry,-rz"`` swaps and flips. Raises ValueError."""
    names = [t.strip() for t in text.split(",")]
    if len(names) != 6:
        raise ValueError(f"the axis map names 6 puck axes, got {len(names)}: {text!r}")
    out = []
    for name in names:
        sign = -1.0 if name.startswith("-") else 1.0
        axis = name.lstrip("+-")
        if axis not in AXES:
            raise ValueError(f"unknown puck axis {axis!r} (one of {', '.join(AXES)})")
        out.append((AXES.index(axis), sign))
    return tuple(out)


@dataclass
class PuckSettings:
    """How deflection becomes motion. Gains are at full deflection (``full_scale`` units);
    ``box_m`` the half-width of the box the position stays in around its start (m);
    ``max_angle_rad`` the bound of each of roll, pitch, yaw around the start."""

    translation_m_s: float = 0.10
    rotation_rad_s: float = 0.5
    full_scale: float = 350.0
    dead_zone: int = 15
    axis_map: tuple[tuple[int, float], ...] = field(
        default_factory=lambda: parse_axis_map("x,y,z,rx,ry,rz")
    )
    box_m: float = 0.15
    max_angle_rad: float = 0.6
    recentre_button: int = 0
    mode_button: int = 1


#: The mode button cycles through these: both, translation only, rotation only.
MODES = ("both", "translation", "rotation")


class PuckIntegrator:
    """The hand pose the puck drives: starts at zero, moves at the deflection's velocity,
    stays in the box. Pure: :meth:`step` is given the time elapsed."""

    def __init__(self, settings: PuckSettings) -> None:
        self.s = settings
        self.pose = [0.0] * 6  # x y z (m), phi theta psi (rad)
        self.deflection = [0] * 6
        self.mode = "both"

    def motion(self, m: Motion) -> None:
        self.deflection = list(m.axes)

    def release(self) -> None:
        """The source is gone: no deflection (the pose holds; never drift on a stale value)."""
        self.deflection = [0] * 6

    def button(self, b: Button) -> str | None:
        """Apply a button; returns what it did (for the log), or None."""
        if not b.pressed:
            return None
        if b.number == self.s.recentre_button:
            self.pose = [0.0] * 6
            return "re-centred"
        if b.number == self.s.mode_button:
            self.mode = MODES[(MODES.index(self.mode) + 1) % len(MODES)]
            return f"mode: {self.mode}"
        return None

    def step(self, dt_s: float) -> tuple[float, ...]:
        """Integrate ``dt_s`` seconds at the current deflection; the bounded pose."""
        for i, (axis, sign) in enumerate(self.s.axis_map):
            if (i < 3 and self.mode == "rotation") or (i >= 3 and self.mode == "translation"):
                continue
            raw = self.deflection[axis]
            if abs(raw) <= self.s.dead_zone:
                continue
            fraction = max(-1.0, min(1.0, raw / self.s.full_scale))
            gain = self.s.translation_m_s if i < 3 else self.s.rotation_rad_s
            bound = self.s.box_m if i < 3 else self.s.max_angle_rad
            self.pose[i] = max(-bound, min(bound, self.pose[i] + sign * fraction * gain * dt_s))
        return tuple(self.pose)


#: A deflection beyond this many times the full scale is no puck's (the device saturates at
#: its full scale): a corrupted event, rejected rather than driven at full speed.
IMPLAUSIBLE_DEFLECTION = 2.0


def implausible_motion(event: Motion, full_scale: float) -> str | None:
    """Why ``event`` cannot come from a puck of ``full_scale`` units, or None."""
    bound = IMPLAUSIBLE_DEFLECTION * full_scale
    for name, value in zip(AXES, event.axes, strict=True):
        if abs(value) > bound:
            return f"axis {name} at {value}, beyond {IMPLAUSIBLE_DEFLECTION:g}× the full scale"
    return None


class SpaceMouseDriver:
    """Reads the puck from ``spnav`` (a spacenavd socket) or ``evdev`` (an input device) and
    streams the integrated pose through ``stream`` every ``1/rate_hz`` s, whatever the device
    sends (spacenavd sends nothing while the puck is still).

    A source that cannot be opened or goes away is reported and re-opened with backoff; the
    stream keeps its rate, holding the last pose, and the log says it is stale until the
    source is back.
    """

    def __init__(
        self,
        stream: P1Stream,
        *,
        spnav: str | None = None,
        evdev: str | None = None,
        settings: PuckSettings | None = None,
        rate_hz: float = 100.0,
        backoff_initial_s: float = 0.2,
        backoff_max_s: float = 5.0,
        log: logging.Logger | None = None,
        clock: Clock | None = None,
    ) -> None:
        if (spnav is None) == (evdev is None):
            raise ValueError("give exactly one source: a spacenavd socket or an evdev device")
        if not 0 < rate_hz <= 1000:
            raise ValueError(f"rate must be within (0, 1000] Hz, got {rate_hz}")
        self.stream = stream
        self.spnav = spnav
        self.evdev = evdev
        self.source = spnav if spnav is not None else evdev
        self.puck = PuckIntegrator(settings or PuckSettings())
        self.rate_hz = rate_hz
        self.backoff = Backoff(backoff_initial_s, backoff_max_s)
        self.log = log or stream.log
        self.stale: str | None = "not connected yet"
        self.events = 0
        self.bad_events = 0
        self.report = RejectionReport(self.log, "event")
        self.last_event_t = 0.0  # monotonic time of the last event (a bench's hook)
        self.clock = clock if clock is not None else MonotonicClock()
        #: stream periods skipped because the loop woke a whole period late or more
        self.missed_ticks = 0
        self._tasks: list[asyncio.Task] = []
        self.worker: Worker | None = None  # the evdev reader (spacenavd is read on the loop)

    async def start(self) -> None:
        if self.spnav is not None:
            self._tasks = [asyncio.ensure_future(self._read_spnav())]
        else:
            self.worker = Worker(f"evdev {self.evdev}", self._evdev_thread)
            self.worker.start()
        self._tasks.append(asyncio.ensure_future(self._stream()))

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self.worker is not None:
            await self.worker.stop()

    # -- health -------------------------------------------------------------------------

    def _gone(self, reason: str) -> None:
        self.puck.release()
        if reason != self.stale:
            self.stale = reason
            self.log.warning("%s; streaming the last pose (stale) until it is back", reason)

    def _back(self) -> None:
        if self.stale is not None:
            self.log.info("%s open (was: %s)", self.source, self.stale)
            self.stale = None

    def _apply(self, event: Motion | Button) -> None:
        self.events += 1
        self.last_event_t = time.monotonic()
        if isinstance(event, Motion):
            why = implausible_motion(event, self.puck.s.full_scale)
            if why is not None:
                self.bad_events += 1
                self.report.reject(why, self.last_event_t)
                return
            self.report.tick(self.last_event_t)
            self.puck.motion(event)
        else:
            did = self.puck.button(event)
            if did:
                self.log.info("button %d: %s", event.number, did)

    # -- the steady stream -----------------------------------------------------------------

    async def _stream(self) -> None:
        last = self.clock.now()
        async for tick in self.clock.ticks(1.0 / self.rate_hz):
            self.missed_ticks += tick.missed  # a suspended process skips ahead, never bursts
            pose = self.puck.step(min(tick.now - last, 0.1))  # a long stall integrates 0.1 s
            last = tick.now
            self.stream.send(PoseSample(tick.now, *pose))

    # -- sources ---------------------------------------------------------------------------

    async def _read_spnav(self) -> None:
        assert self.spnav is not None
        while True:
            try:
                reader, writer = await asyncio.open_unix_connection(self.spnav)
            except OSError as exc:
                self._gone(f"cannot connect to spacenavd at {self.spnav}: {os_error_words(exc)}")
                await self.clock.sleep(self.backoff.next())
                continue
            self.backoff.reset()
            self._back()
            try:
                while True:  # v0: write nothing, read 32-byte events
                    data = await reader.readexactly(SPNAV_EVENT.size)
                    try:
                        event = decode_spnav_event(data)
                    except ValueError as exc:
                        self.bad_events += 1
                        self.log.warning("%s: event dropped: %s", self.spnav, exc)
                        continue
                    self._apply(event)
            except (asyncio.IncompleteReadError, OSError) as exc:
                reason = (
                    "closed the connection" if isinstance(exc, EOFError) else os_error_words(exc)
                )
                self._gone(f"spacenavd at {self.spnav} went away ({reason})")
            finally:
                writer.close()
                with contextlib.suppress(Exception):
                    await writer.wait_closed()
            await self.clock.sleep(self.backoff.next())

    def _evdev_thread(self, worker: Worker) -> None:
        """Read ``input_event`` records from the device file (on the worker's thread), and
        re-open it with backoff when it cannot be opened or goes away."""
        assert self.evdev is not None
        while not worker.stopping:
            try:
                fd = os.open(self.evdev, os.O_RDONLY | os.O_NONBLOCK)
            except OSError as exc:
                worker.post(self._gone, f"{self.evdev}: {os_error_words(exc)}")
                worker.pause(self.backoff.next())
                continue
            self.backoff.reset()
            worker.post(self._back)
            try:
                self._read_events(worker, fd)
            except (OSError, EOFError) as exc:
                worker.post(self._gone, f"{self.evdev}: {os_error_words(exc)}")
                worker.pause(self.backoff.next())
            finally:
                os.close(fd)

    def _read_events(self, worker: Worker, fd: int) -> None:
        """Read until the device ends or fails (raises) or the worker stops (returns); a
        read waits :data:`EVDEV_SLICE_S` at most, so that a stop is seen at once."""
        decoder = EvdevDecoder()
        seen = False  # anything read yet: a FIFO stand-in reads as ended until it has a writer
        while not worker.stopping:
            ready, _, _ = select.select([fd], [], [], EVDEV_SLICE_S)
            if not ready:
                continue
            try:
                data = os.read(fd, 64 * INPUT_EVENT.size)
            except BlockingIOError:
                continue
            if not data and not seen:
                worker.pause(EVDEV_SLICE_S)  # a FIFO with no writer yet: wait for one
                continue
            if not data:
                raise EOFError("the device ended (unplugged, or the writer went away)")
            seen = True
            events = decoder.feed(data)
            if events:
                worker.post(self._apply_all, events)

    def _apply_all(self, events: list[Motion | Button]) -> None:
        for event in events:
            self._apply(event)


def settings_from(
    translation_m_s: float,
    rotation_rad_s: float,
    dead_zone: int,
    axes: str,
    box_m: float,
    max_angle_rad: float,
    full_scale: float,
    recentre_button: int,
    mode_button: int,
) -> PuckSettings:
    """Checked :class:`PuckSettings` (the command line's); raises ValueError naming the bad one."""
    positive: Sequence[tuple[str, float]] = (
        ("translation gain", translation_m_s),
        ("rotation gain", rotation_rad_s),
        ("box", box_m),
        ("max angle", max_angle_rad),
        ("full scale", full_scale),
    )
    for name, value in positive:
        if not value > 0 or value == float("inf"):
            raise ValueError(f"{name} must be positive and finite, got {value}")
    if dead_zone < 0:
        raise ValueError(f"dead zone must be ≥ 0, got {dead_zone}")
    return PuckSettings(
        translation_m_s,
        rotation_rad_s,
        full_scale,
        dead_zone,
        parse_axis_map(axes),
        box_m,
        max_angle_rad,
        recentre_button,
        mode_button,
    )
