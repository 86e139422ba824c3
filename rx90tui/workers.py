"""Device threads that hand their work to the daemon's loop, and OS errors in words.

Some devices have no asyncio API (pyserial, a blocking ``/dev/input`` read): each is read
on a thread of its own. :class:`Worker` is that thread, written once for the Flock of Birds,
the 3D mouse's evdev reader and the V+ link:

- the device code gives one blocking step (read what is there, for at most a short slice)
  and checks :attr:`Worker.stopping` between steps; :meth:`Worker.pause` waits out a backoff
  but ends at once on a stop. As VRPN's serial tracker base gives each device only
  ``get_report``/``reset``, the device code never starts, stops or joins a thread itself;
- :meth:`Worker.post` hands a call to the loop, **bounded** (at most ``max_pending`` calls
  waiting, the rest dropped and counted: a loop that falls behind is never buried under a
  backlog of stale poses) and **guarded** (a loop that has closed, at exit, drops the call
  instead of raising ``RuntimeError`` in the thread);
- :meth:`Worker.stop` sets the stop, wakes the step if the device gave a way to
  (``wake``), and joins the thread (from the loop, off it).

:func:`os_error_words` is the one way a device error becomes an operator's words.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import threading
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

#: Calls a worker may have waiting on the loop before it drops new ones (about 1 s of a
#: tracker at 100 Hz; a loop that far behind is already holding the arm).
MAX_PENDING = 128
#: Seconds :meth:`Worker.stop` waits for the thread to end.
JOIN_TIMEOUT_S = 5.0

#: What an errno usually means for a device or a local service, said after the OS's words.
_HINTS: dict[int, str] = {
    errno.ENOENT: "not there: is it plugged in, or its program running?",
    errno.EACCES: "no permission: see the device's group in docs/troubleshooting.md",
    errno.EPERM: "no permission: see the device's group in docs/troubleshooting.md",
    errno.EBUSY: "busy: another program holds it",
    errno.EAGAIN: "busy: another program holds it",
    errno.ECONNREFUSED: "nobody is listening: is its program running?",
    errno.ENODEV: "unplugged?",
    errno.ENXIO: "unplugged?",
    errno.EIO: "unplugged or failing?",
}


def os_error_words(exc: BaseException) -> str:
    """An error from a device or a local socket, as an operator reads it: the OS's words
    once (pyserial repeats them inside its own message), then what they usually mean here.

    An error with no errno is its own message (or its type's name when it has none)."""
    code = getattr(exc, "errno", None)
    if not isinstance(code, int) or code <= 0:
        text = str(exc).strip()
        if "exclusively lock" in text:  # pyserial's words when another program holds it
            code = errno.EAGAIN
        else:
            return text or type(exc).__name__
    words = os.strerror(code)
    hint = _HINTS.get(code)
    return f"{words} ({hint})" if hint else words


def call_soon_guarded(loop: asyncio.AbstractEventLoop, fn: Callable[..., Any], *args: Any) -> bool:
    """``loop.call_soon_threadsafe(fn, *args)`` from a thread; False if the loop has closed
    (at exit nobody waits for the call any more: it is dropped, not raised in the thread)."""
    try:
        loop.call_soon_threadsafe(fn, *args)
    except RuntimeError:
        return False
    return True


class Worker:
    """One device thread; see the module docstring.

    ``run(worker)`` is the thread's body: it loops until :attr:`stopping`. ``wake``, if
    given, is called by :meth:`stop` to end a blocking step early (close a file, notify a
    condition). ``name`` names the thread and the log lines.
    """

    def __init__(
        self,
        name: str,
        run: Callable[[Worker], None],
        *,
        wake: Callable[[], None] | None = None,
        max_pending: int = MAX_PENDING,
    ) -> None:
        self.name = name
        self._run = run
        self._wake = wake
        self.max_pending = max_pending
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pending = 0
        self._pending_lock = threading.Lock()
        #: calls dropped because the loop had ``max_pending`` waiting, or had closed
        self.dropped = 0
        #: an exception that ended the body (a bug: logged with its traceback)
        self.failure: BaseException | None = None

    # --- life (from the loop, or any thread for stop_blocking) ---------------------------
    def start(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        """Start the thread; posts go to ``loop`` (default: the running loop; started
        from a thread with none, the worker only runs, and :meth:`post` drops)."""
        if self._thread is not None:
            raise RuntimeError(f"{self.name}: already started")
        if loop is None:
            with contextlib.suppress(RuntimeError):
                loop = asyncio.get_running_loop()
        self._loop = loop
        self._stop.clear()
        self._thread = threading.Thread(target=self._main, name=self.name, daemon=True)
        self._thread.start()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def stopping(self) -> bool:
        """True once :meth:`stop` was asked: the body returns at its next check."""
        return self._stop.is_set()

    def request_stop(self) -> None:
        """Ask the body to end (and wake it), without waiting."""
        self._stop.set()
        if self._wake is not None:
            with contextlib.suppress(Exception):  # a wake on a device already gone
                self._wake()

    def stop_blocking(self, timeout_s: float = JOIN_TIMEOUT_S) -> bool:
        """Stop and join (blocking: off the loop). False if the thread did not end in time."""
        self.request_stop()
        thread, self._thread = self._thread, None
        if thread is None or thread is threading.current_thread():
            return True
        thread.join(timeout_s)
        if thread.is_alive():
            log.error("%s: the thread did not end within %g s", self.name, timeout_s)
            return False
        return True

    async def stop(self, timeout_s: float = JOIN_TIMEOUT_S) -> bool:
        """Stop and join, from the loop, without blocking it."""
        return await asyncio.to_thread(self.stop_blocking, timeout_s)

    # --- in the thread -------------------------------------------------------------------
    def pause(self, seconds: float) -> bool:
        """Wait ``seconds`` (a backoff) or until a stop; True if stopping."""
        return self._stop.wait(seconds)

    def post(self, fn: Callable[..., Any], *args: Any) -> bool:
        """Hand ``fn(*args)`` to the loop; False (and counted in :attr:`dropped`) if the
        loop has ``max_pending`` calls of this worker waiting, or has closed."""
        loop = self._loop
        with self._pending_lock:
            if loop is None or self._pending >= self.max_pending:
                self.dropped += 1
                return False
            self._pending += 1
        if not call_soon_guarded(loop, self._deliver, fn, args):
            with self._pending_lock:
                self._pending -= 1
                self.dropped += 1
            return False
        return True

    def _deliver(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
        with self._pending_lock:
            self._pending -= 1
        fn(*args)

    def _main(self) -> None:
        try:
            self._run(self)
        except Exception as exc:  # a bug in the device code: say it, never die silently
            self.failure = exc
            log.exception("%s: the device thread failed", self.name)
