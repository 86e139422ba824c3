"""A TCP client that keeps reconnecting: the master-site client and the IGRIP mirror share it.

One task connects (bounded by a timeout), runs a session until the peer closes or the link
drops, and tries again with capped exponential backoff, waiting on the injectable clock. It
keeps one ``*_Stat`` state true to what is happening:

- ``1`` while connected;
- ``-1`` after a failed attempt, or when the *peer* closed or the link dropped (a fault);
- ``0`` when the *daemon* closed it (:meth:`ReconnectingClient.stop`): 1 → 0 directly, never
  through -1, and the ``connection`` event says who closed it.

Why an attempt failed (``connection refused``, ``timed out``, ``no route to host``…) is logged
at WARNING the first time, then at most every :data:`RETRY_LOG_INTERVAL_S` seconds while the
same reason persists (at once if it changes); every attempt is still counted.

:meth:`~ReconnectingClient.stop` provably ends the task: it sets a stop flag that the loop
checks after every wait, and cancels again until the task is done. On Python 3.11
``asyncio.wait_for`` can swallow a cancel that lands while a connect completes, hence
``asyncio.timeout`` and the flag.
"""

from __future__ import annotations

import abc
import asyncio
import errno
import logging
import socket
from collections.abc import Awaitable, Callable

from rx90tui.clock import Backoff, Clock
from rx90tui.core.events import ConnectionChanged
from rx90tui.core.state import DaemonState

#: Seconds between two WARNINGs about the same failure while retrying (clock time).
RETRY_LOG_INTERVAL_S = 30.0
#: Seconds :meth:`ReconnectingClient.stop` waits for the task after a cancel before it
#: cancels again (a cancel swallowed during connect is followed by the stop flag's check).
STOP_RECANCEL_S = 0.1

Opener = Callable[[str, int], Awaitable[tuple[asyncio.StreamReader, asyncio.StreamWriter]]]

_NO_ROUTE = {errno.EHOSTUNREACH, errno.ENETUNREACH, errno.EHOSTDOWN, errno.ENETDOWN}


def describe_connect_error(exc: BaseException, timeout_s: float) -> str:
    """Why a connection attempt failed, in an operator's words."""
    if isinstance(exc, TimeoutError):
        return f"timed out after {timeout_s:g} s"
    if isinstance(exc, ConnectionRefusedError):
        return "connection refused"
    if isinstance(exc, socket.gaierror):
        return f"cannot resolve the host name ({exc.strerror or exc})"
    if isinstance(exc, OSError):
        if exc.errno in _NO_ROUTE:
            return "no route to host"
        text = str(exc)
        # several addresses (a name resolving to IPv4 and IPv6): asyncio joins the errors
        if "Connection refused" in text:
            return "connection refused"
        return exc.strerror or text
    return str(exc)


class ReconnectingClient(abc.ABC):
    """Connect to ``address()``, run :meth:`session`, reconnect with backoff until stopped.

    Subclasses give :meth:`address`, :meth:`session` and :attr:`peer`, and may hook
    :meth:`on_started`, :meth:`on_connect_failed`, :meth:`on_up`, :meth:`on_down` and
    :meth:`on_ended`. ``role`` is the ``connection`` events' role (``"site"``, ``"igrip"``);
    ``stat_name`` the ``*_Stat`` state kept. Times in seconds.
    """

    def __init__(
        self,
        state: DaemonState,
        clock: Clock,
        *,
        role: str,
        stat_name: str,
        log: logging.Logger,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 1.0,
        connect_timeout_s: float = 1.0,
        open_connection: Opener | None = None,
    ) -> None:
        self.state = state
        self.clock = clock
        self.role = role
        self.stat_name = stat_name
        self.log = log
        self.backoff = Backoff(backoff_initial_s, backoff_max_s)
        self.connect_timeout_s = connect_timeout_s
        self._open = open_connection or asyncio.open_connection
        self.task: asyncio.Task | None = None
        self.connected = False
        self.attempts = 0  # connection attempts that failed since the last success
        self._stopping = False
        self._stop_reason = "closed by the daemon"
        self._failure: str | None = None  # the reason last logged at WARNING
        self._failure_logged_at = 0.0
        self._failures_since_log = 0

    # -- what a subclass gives --------------------------------------------------------------
    @abc.abstractmethod
    def address(self) -> tuple[str, int]:
        """Where to connect, read at every attempt (the platform table may have changed)."""

    def peer(self, host: str, port: int) -> str:
        """The ``peer`` of this client's ``connection`` events."""
        return f"{host}:{port}"

    def source(self, host: str, port: int) -> str:
        """Who this client is, in the log and on the bus (``"igrip 127.0.0.1:7040"``)."""
        return f"{self.role} {host}:{port}"

    @abc.abstractmethod
    async def session(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, source: str
    ) -> str:
        """Talk to the peer until it closes; return why it ended (``"closed by the site"``)."""

    def on_started(self) -> None:  # noqa: B027 (an optional hook: nothing by default)
        """The task started (before the first attempt)."""

    def on_connect_failed(self, source: str, reason: str) -> None:  # noqa: B027 (an optional hook: nothing by default)
        """An attempt failed for ``reason``."""

    def on_up(self, source: str, writer: asyncio.StreamWriter) -> None:  # noqa: B027 (an optional hook: nothing by default)
        """Connected (``*_Stat`` is already 1)."""

    def on_down(self, source: str, why: str) -> None:  # noqa: B027 (an optional hook: nothing by default)
        """The connection ended for ``why`` (``*_Stat`` already says by whom)."""

    def on_ended(self) -> None:  # noqa: B027 (an optional hook: nothing by default)
        """The task ended (stopped): ``*_Stat`` is 0."""

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> None:
        """Start the task (no-op while it runs)."""
        if self.task is None or self.task.done():
            self._stopping = False
            self.task = asyncio.ensure_future(self._run())

    async def stop(self, why: str = "closed by the daemon") -> None:
        """End the task for ``why`` and wait until it has ended; ``*_Stat`` goes to 0.

        Cancels again every :data:`STOP_RECANCEL_S` until the task is done: a cancel that
        is swallowed is followed by the stop flag's check at the loop's next step.
        """
        self._stopping = True
        self._stop_reason = why
        task = self.task
        if task is not None:
            while not task.done():
                task.cancel()
                await asyncio.wait({task}, timeout=STOP_RECANCEL_S)
            self.task = None
        self.state.set_state(self.stat_name, 0)

    # -- the loop -----------------------------------------------------------------------------
    def _set_stat(self, value: int) -> None:
        self.state.set_state(self.stat_name, value)

    def _publish(self, source: str, host: str, port: int, up: bool, detail: str) -> None:
        self.state.bus.publish(
            ConnectionChanged(self.role, self.peer(host, port), up, detail), source
        )

    def _note_failure(self, source: str, reason: str, delay_s: float) -> None:
        """Log a failed attempt: WARNING once per reason, then rate-limited."""
        self.attempts += 1
        now = self.clock.now()
        if reason != self._failure:
            self._failure, self._failure_logged_at, self._failures_since_log = reason, now, 0
            self.log.warning(
                "%s: cannot connect: %s; retrying (every %g s at most)",
                source,
                reason,
                self.backoff.max_s,
            )
        elif now - self._failure_logged_at >= RETRY_LOG_INTERVAL_S:
            self.log.warning(
                "%s: still cannot connect: %s (%d more attempts)",
                source,
                reason,
                self._failures_since_log + 1,
            )
            self._failure_logged_at, self._failures_since_log = now, 0
        else:
            self._failures_since_log += 1
            self.log.debug("%s: cannot connect: %s; retry in %.2f s", source, reason, delay_s)

    async def _run(self) -> None:
        self.backoff.reset()
        self.on_started()
        try:
            while not self._stopping:
                host, port = self.address()
                source = self.source(host, port)
                try:
                    async with asyncio.timeout(self.connect_timeout_s):
                        reader, writer = await self._open(host, port)
                except (TimeoutError, OSError) as exc:
                    reason = describe_connect_error(exc, self.connect_timeout_s)
                    self._set_stat(-1)
                    self.on_connect_failed(source, reason)
                    delay = self.backoff.next()
                    self._note_failure(source, reason, delay)
                    if self._stopping:
                        break
                    await self.clock.sleep(delay)
                    continue
                if self._stopping:  # a stop whose cancel this connect swallowed
                    writer.close()
                    break
                if self._failure is not None:
                    self.log.info("%s: connected after %d failed attempts", source, self.attempts)
                self.backoff.reset()
                self.attempts, self._failure = 0, None
                await self._connected(reader, writer, source, host, port)
        finally:
            self.connected = False
            self._set_stat(0)
            self.on_ended()

    async def _connected(
        self,
        reader: asyncio.StreamReader,
        writer: asyncio.StreamWriter,
        source: str,
        host: str,
        port: int,
    ) -> None:
        self.connected = True
        self._set_stat(1)
        self._publish(source, host, port, True, "")
        self.on_up(source, writer)
        why = "closed"
        cancelled = False
        try:
            why = await self.session(reader, writer, source)
        except OSError as exc:
            why = f"connection lost: {exc}"
        except asyncio.CancelledError:
            cancelled = True
            raise
        finally:
            self.connected = False
            writer.close()
            if self._stopping or cancelled:  # the daemon closed it: not a fault
                why = self._stop_reason
                self._set_stat(0)
            else:
                self._set_stat(-1)
            self._publish(source, host, port, False, why)
            self.on_down(source, why)
