"""The session recorder: every event on the daemon's bus, to a JSON Lines file (SPEC §8).

The bus calls :meth:`Recorder._on_event` on the daemon's loop thread, for every event, so that
callback only appends to a queue (O(1), never blocks, never does I/O). A writer thread drains
the queue, encodes the events (:mod:`rx90tui.record.format`) and writes them:

- **at least every** ``flush_interval_s`` (each batch is one ``write`` system call on an
  unbuffered file, so what is written is in the kernel's hands: a SIGKILL loses at most the
  batch being written, cut at a line — the reader skips that last partial line), and **at
  once** on every ``safety`` or ``hold`` event (which are also ``fsync``-ed, to survive a crash
  of the machine).
- **Nothing important is lost.** The queue holds ``queue_events`` events (200 000 by default:
  over three minutes of 1 kHz samples plus telemetry). Should the writer fall behind that far,
  the high-rate kinds (``sample``, ``joints``) are decimated first — one in ten kept past half
  the capacity, none past the capacity — while every other kind (parameter, platform, state,
  hold, move, safety, rejected, connection, teleop, log) is always queued. The overflow is
  written to the file (a ``recorder`` event with the counts), published as a ``log`` warning,
  and counted in :meth:`Recorder.status`.
- **Failures are reported at once and never stop the daemon.** An unwritable path, or a write
  that fails (disk full, file-size limit), sets ``status().error``, logs an error and publishes
  a ``log`` event at level ``error`` on the daemon's loop; recording stops, the daemon and the
  arm carry on.
- **Rotation.** A part larger than ``rotate_bytes`` is closed at the next batch and the session
  continues in ``FILE.1``, ``FILE.2``, …, each beginning with its own header; closed parts are
  gzipped in a background thread when ``compress_rotated`` is on (``FILE.gz``, ``FILE.1.gz``).
"""

from __future__ import annotations

import asyncio
import errno
import gzip
import logging
import os
import shutil
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from rx90tui import __version__
from rx90tui.clock import Clock
from rx90tui.core.events import (
    Event,
    EventBus,
    JointsSampled,
    LogNoted,
    RecorderReported,
    SampleReceived,
)
from rx90tui.core.state import DaemonState
from rx90tui.record.format import (
    encode_event,
    encode_header,
    part_path,
    session_parts,
)
from rx90tui.record.settings import RecordSettings

log = logging.getLogger("rx90tui.record")

#: Kinds that arrive at up to the tracker's or the telemetry's rate: decimated on overflow.
HIGH_RATE_KINDS = (SampleReceived.kind, JointsSampled.kind)
#: Kinds written (and fsync-ed) at once.
URGENT_KINDS = frozenset({"safety", "hold"})
#: Past half the queue's capacity, one high-rate event in this many is kept.
DECIMATION = 10
#: Events encoded per write system call, at most (bounds the memory of one batch).
BATCH_EVENTS = 4096

Opener = Callable[[Path], BinaryIO]


def default_session_name(wall_s: float) -> str:
    """The file name of a recording started at ``wall_s`` (Unix time, s), local time:
    ``session-YYYYmmdd-HHMMSS.jsonl`` (in the working directory)."""
    return time.strftime("session-%Y%m%d-%H%M%S.jsonl", time.localtime(wall_s))


def open_exclusive(path: Path) -> BinaryIO:
    """Create ``path`` for writing, unbuffered; fail if it exists (never overwrite a session)."""
    return open(path, "xb", buffering=0)  # noqa: SIM115 (the writer thread owns and closes it)


@dataclass(frozen=True)
class RecordingSource:
    """What the recorder reads of the daemon (``Daemon.recording_source()`` builds it).

    ``bus``: every event on it is recorded; ``clock``: the recorder's own lines and headers
    are stamped with it; ``state``: the fields and platform addresses written in each part's
    header (None: not written); ``header_config``: returns the configuration in force, for the
    header; ``settings``: the ``[record]`` section; ``call_soon``: runs a function on the
    daemon's loop from any thread (raises RuntimeError before the daemon starts).
    """

    bus: EventBus
    clock: Clock
    state: DaemonState | None
    header_config: Callable[[], dict[str, Any]]
    settings: RecordSettings
    call_soon: Callable[..., None]


@dataclass(frozen=True)
class RecorderStatus:
    """What the recorder is doing, for the console and the log.

    ``path``: the session's file as given; ``part_path``: the file being written now;
    ``bytes_written``: uncompressed bytes written over all parts (headers included);
    ``events_written``: event lines written; ``events_dropped``: high-rate events decimated
    on overflow; ``queued``: events waiting for the writer; ``error``: why recording stopped
    (None while it is fine); ``active``: events are being recorded.
    """

    path: str
    part_path: str
    active: bool
    bytes_written: int
    events_written: int
    events_dropped: int
    queued: int
    error: str | None


class Recorder:
    """Records everything published on ``source.bus`` to the session file ``path``.

    ``settings`` default to ``source.settings``. ``opener`` creates each part's file (default
    :func:`open_exclusive`); tests give one that blocks or fails.
    """

    def __init__(
        self,
        source: RecordingSource,
        path: str | Path,
        settings: RecordSettings | None = None,
        *,
        opener: Opener | None = None,
    ) -> None:
        self.source = source
        self.path = Path(path)
        self.settings = settings or source.settings
        self._opener = opener or open_exclusive
        capacity = self.settings.queue_events
        self._capacity = capacity
        self._decimate_above = capacity // 2
        # The deque is the queue: append and popleft are atomic, so the loop thread and the
        # writer thread share it without a lock. Its bound is enforced on high-rate kinds only.
        self._queue: deque[Event] = deque()
        self._wake = threading.Event()
        self._dropped = dict.fromkeys(HIGH_RATE_KINDS, 0)  # fixed keys: safe to read while written
        self._skip = 0
        self._closed = True  # no events accepted until started, nor after stop or failure
        self._stopping = False
        self._finished = False
        self._finish_lock = threading.Lock()
        self._started = False
        self._starting: asyncio.Future[None] | None = None
        self._closing: asyncio.Future[None] | None = None
        self._start_header: tuple[float, float, dict[str, Any]] = (0.0, 0.0, {})
        self._error: str | None = None
        self._unsubscribe: Callable[[], None] | None = None
        self._thread: threading.Thread | None = None
        self._compressors: list[threading.Thread] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._file: BinaryIO | None = None
        self._part = 0
        self._part_bytes = 0
        self._bytes_written = 0
        self._events_written = 0
        self._dropped_reported = 0
        self._overflowing = False
        self._config: dict[str, Any] = {}

    # -- life cycle ----------------------------------------------------------------------------
    # Each of start and stop has a blocking form (for a caller off the daemon's loop: tests,
    # tools) and an async form for the loop, which hands the disk's part (creating the file,
    # joining the writer and gzip threads) to a worker thread: the loop never waits for the disk.
    def start(self) -> None:
        """Open the file and start recording; a failure is reported (``status().error``).

        Never raises for an I/O problem: the daemon keeps running without a recording. Blocks
        while the file is created: on the daemon's loop use :meth:`start_async`.
        """
        if self._begin_start():
            self._opened(self._open_first())

    async def start_async(self) -> None:
        """:meth:`start`, the file created on a worker thread."""
        if not self._begin_start():
            if self._starting is not None:
                await asyncio.shield(self._starting)
            return
        self._starting = asyncio.ensure_future(self._open_on_a_thread())
        await asyncio.shield(self._starting)

    async def _open_on_a_thread(self) -> None:
        self._opened(await asyncio.to_thread(self._open_first))

    def _begin_start(self) -> bool:
        """The loop's part of the start: subscribe, and note what the header says. Events
        published from here on are queued, and written after the header once the file is open."""
        if self._started:
            return False
        self._started = True
        try:
            self._loop = asyncio.get_running_loop()
        except RuntimeError:
            self._loop = None
        try:
            self._config = self.source.header_config()
        except Exception as exc:  # the header must not stop the recording; say why it is thin
            self._config = {"error": f"configuration could not be written: {exc}"}
        clock = self.source.clock
        # the state now, read with the subscription: the events that follow start from it
        self._start_header = (clock.now(), clock.wall(), self._initial_state())
        self._closed = False
        self._unsubscribe = self.source.bus.subscribe(self._on_event)
        return True

    def _open_first(self) -> str | None:
        """The disk's part of the start (any thread): part 0 created with its header, or why
        it could not be."""
        existing = session_parts(self.path)
        if existing:
            return f"{existing[0]} already exists; choose another file name (a session is never overwritten)"
        try:
            self._open_part(0, *self._start_header)
        except OSError as exc:
            return f"cannot create {self.path}: {exc.strerror or exc}"
        return None

    def _opened(self, error: str | None) -> None:
        """Back on the starting thread: start the writer, or report why there is no recording."""
        if error is not None:
            if self._unsubscribe is not None:
                self._unsubscribe()
                self._unsubscribe = None
            self._queue.clear()
            self._finished = True  # nothing to close
            self._fail(error, from_writer=False)
            return
        self._thread = threading.Thread(target=self._run, name="rx90tui-recorder", daemon=True)
        self._thread.start()
        log.info("recording the session to %s", self.path)

    def stop(self) -> None:
        """Stop recording: write what is queued, close the file, finish compressing. Idempotent.

        Blocks until the file is closed: on the daemon's loop use :meth:`stop_async`.
        """
        self._begin_stop()
        self._finish_stop()

    async def stop_async(self) -> None:
        """:meth:`stop`, the wait for the writer and gzip threads on a worker thread. Returns
        once the file is closed (everything queued before the stop written, the last batch
        ``fsync``-ed); safe to call again, or while :meth:`start_async` runs."""
        if self._starting is not None:
            await asyncio.shield(self._starting)
        self._begin_stop()
        if self._closing is None:
            self._closing = asyncio.ensure_future(asyncio.to_thread(self._finish_stop))
        await asyncio.shield(self._closing)

    def _begin_stop(self) -> None:
        """No event accepted from now on; the writer drains the queue, writes ``stopped``, ends."""
        if self._stopping:
            return
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        self._closed = True
        self._stopping = True
        self._wake.set()

    def _finish_stop(self) -> None:
        with self._finish_lock:
            if self._finished:
                return
            if self._thread is not None:
                self._thread.join()
            for thread in self._compressors:
                thread.join()
            self._finished = True
        if self._started and self._error is None:
            log.info(
                "recording stopped: %s, %d events, %d bytes",
                self.path,
                self._events_written,
                self._bytes_written,
            )

    @property
    def finished(self) -> bool:
        """Stopped and its file closed, or it could not start: nothing left to wait for."""
        return self._finished

    def status(self) -> RecorderStatus:
        """A snapshot (safe to call from any thread)."""
        thread = self._thread
        return RecorderStatus(
            path=str(self.path),
            part_path=str(part_path(self.path, self._part)),
            active=not self._closed and thread is not None and thread.is_alive(),
            bytes_written=self._bytes_written,
            events_written=self._events_written,
            events_dropped=sum(self._dropped.values()),
            queued=len(self._queue),
            error=self._error,
        )

    # -- the bus side (daemon loop thread): O(1), never blocks ---------------------------------
    def _on_event(self, event: Event) -> None:
        if self._closed:
            return
        kind = event.payload.kind
        if kind in self._dropped:
            queued = len(self._queue)
            if queued >= self._decimate_above:
                self._skip += 1
                if queued >= self._capacity or self._skip % DECIMATION:
                    self._dropped[kind] += 1
                    return
        self._queue.append(event)
        if kind in URGENT_KINDS:
            self._wake.set()

    # -- the writer thread ---------------------------------------------------------------------
    def _run(self) -> None:
        poll_s = self.settings.flush_interval_s / 2  # a batch waits at most this, plus its write
        try:
            while True:
                self._wake.wait(poll_s)
                self._wake.clear()
                stopping = self._stopping  # read before draining: what was queued before stop()
                self._drain()
                if stopping:
                    self._write_batch([self._recorder_event("stopped")], urgent=True)
                    break
        except OSError as exc:
            self._fail(f"writing {part_path(self.path, self._part)} failed: {exc.strerror or exc}")
        except Exception as exc:  # a bug: report it like an I/O failure rather than die silently
            log.exception("recorder writer failed")
            self._fail(f"recorder failed: {exc!r}")
        finally:
            self._close_file()

    def _drain(self) -> None:
        queue = self._queue
        while queue:
            lines: list[bytes] = []
            urgent = False
            while queue and len(lines) < BATCH_EVENTS:
                event = queue.popleft()
                urgent = urgent or event.kind in URGENT_KINDS
                lines.append(encode_event(event))
            self._write_batch(lines, urgent)
        dropped = sum(self._dropped.values())
        newly = dropped - self._dropped_reported
        if newly and not self._overflowing:  # once per overflow episode, not once per batch
            self._publish(
                LogNoted(
                    "warning",
                    f"recording queue overflowed ({self._capacity} events): samples and "
                    f"telemetry are being decimated ({dropped} dropped so far)",
                )
            )
        self._overflowing = newly > 0
        if newly:
            self._dropped_reported = dropped
            self._write_batch([self._recorder_event("overflow", newly)], True)

    def _recorder_event(self, what: str, newly_dropped: int | None = None) -> bytes:
        """A ``recorder`` line about the recorder itself, with its counts so far."""
        clock = self.source.clock
        report = RecorderReported(
            event=what,
            events_written=self._events_written,
            dropped=dict(self._dropped),
            queue_events=self._capacity,
            newly_dropped=newly_dropped,
        )
        return encode_event(Event(clock.now(), clock.wall(), "recorder", report))

    def _write_batch(self, lines: list[bytes], urgent: bool) -> None:
        assert self._file is not None
        data = b"".join(lines)
        self._write(data)
        self._events_written += len(lines)
        if urgent:
            self._sync()
        rotate = self.settings.rotate_bytes
        if rotate and self._part_bytes >= rotate:
            self._rotate()

    def _write(self, data: bytes) -> None:
        """Write all of ``data`` (an unbuffered file may take it in several calls)."""
        assert self._file is not None
        view = memoryview(data)
        while view:
            written = self._file.write(view)
            if written is None:  # a buffered file takes everything
                written = len(view)
            if written <= 0:
                raise OSError(errno.ENOSPC, "no byte could be written")
            view = view[written:]
            self._part_bytes += written
            self._bytes_written += written

    def _sync(self) -> None:
        """Push the written bytes to the disk itself (survives a machine crash, not only a kill)."""
        assert self._file is not None
        try:
            descriptor = self._file.fileno()
        except (AttributeError, OSError, ValueError):  # a file-like without a descriptor
            return
        os.fsync(descriptor)  # an error here (EIO, ENOSPC) is a real write failure

    def _open_part(self, part: int, t: float, wall: float, initial: dict[str, Any]) -> None:
        """Create part ``part`` and write its header: the time (daemon clock, Unix) and the
        fields and platforms it starts from."""
        path = part_path(self.path, part)
        self._file = self._opener(path)
        self._part = part
        self._part_bytes = 0
        self._write(
            encode_header(
                part=part,
                t=t,
                wall=wall,
                config=self._config,
                project_version=__version__,
                initial=initial,
            )
        )

    def _initial_state(self) -> dict[str, Any]:
        """The fields and platform addresses now (what a part's events start from).

        At a rotation this is read from the writer thread: a snapshot taken while the loop may
        be changing a field, which the next ``param`` event in the file then states exactly.
        """
        state = self.source.state
        if state is None:
            return {}
        try:
            fields = dict(state.fields)
            platforms = {}
            for number in range(5):
                entry = state.platforms[number]
                platforms[str(number)] = {
                    "name": entry.name,
                    "host": entry.host,
                    "port": entry.port,
                }
        except Exception as exc:  # a snapshot is a convenience: never fail the recording for it
            return {"error": f"state could not be read: {exc!r}"}
        return {"fields": fields, "platforms": platforms}

    def _close_file(self) -> None:
        file, self._file = self._file, None
        if file is not None:
            try:
                file.close()
            except OSError as exc:
                if self._error is None:
                    self._fail(
                        f"closing {part_path(self.path, self._part)} failed: {exc.strerror or exc}"
                    )

    def _rotate(self) -> None:
        closed = part_path(self.path, self._part)
        self._close_file()
        clock = self.source.clock
        self._open_part(self._part + 1, clock.now(), clock.wall(), self._initial_state())
        log.info("recording continues in %s", part_path(self.path, self._part))
        if self.settings.compress_rotated:
            thread = threading.Thread(
                target=self._compress, args=(closed,), name="rx90tui-gzip", daemon=True
            )
            self._compressors.append(thread)
            thread.start()

    def _compress(self, plain: Path) -> None:
        """Gzip a closed part: write ``.gz.tmp``, rename it, then remove the plain file."""
        packed = plain.with_name(plain.name + ".gz")
        tmp = plain.with_name(plain.name + ".gz.tmp")
        try:
            with open(plain, "rb") as src, gzip.open(tmp, "wb", compresslevel=6) as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
            os.replace(tmp, packed)
            plain.unlink()
        except OSError as exc:  # the plain part stays, still readable: report, keep recording
            tmp.unlink(missing_ok=True)
            message = f"compressing {plain} failed ({exc.strerror or exc}); it is kept uncompressed"
            log.error("recorder: %s", message)
            self._publish(LogNoted("error", message))

    # -- reporting -----------------------------------------------------------------------------
    def _fail(self, reason: str, *, from_writer: bool = True) -> None:
        self._closed = True
        self._error = reason
        log.error("recording stopped: %s (the daemon keeps running)", reason)
        self._publish(LogNoted("error", f"recording stopped: {reason}"), direct_ok=not from_writer)

    def _publish(self, note: LogNoted, *, direct_ok: bool = False) -> None:
        """Publish on the daemon's bus from its loop thread (the bus is not thread-safe)."""
        bus = self.source.bus

        def publish() -> None:
            bus.publish(note, "recorder")

        try:
            self.source.call_soon(publish)  # thread-safe; raises if the daemon is not started
            return
        except RuntimeError:  # not started yet, or its loop closed: the loop start() ran on
            pass
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(publish)
                return
            except RuntimeError:  # closed meanwhile
                pass
        if direct_ok:  # no loop anywhere: the caller's thread is the only one using the bus
            publish()


__all__ = [
    "Recorder",
    "RecorderStatus",
    "RecordingSource",
    "default_session_name",
    "open_exclusive",
    "HIGH_RATE_KINDS",
    "URGENT_KINDS",
    "DECIMATION",
]
