"""What the console's panels and keys use of the daemon: one interface, two implementations.

- :class:`~rx90tui.console.bridge.DaemonBridge`: the console hosts the daemon in-process (on
  its own thread); quitting or losing the terminal stops the cell.
- :class:`~rx90tui.console.remote.RemoteBridge`: ``rx90tui attach``, the same console over a
  running daemon's control socket; quitting leaves the daemon running.

Reads return at once from buffers (never wait on the daemon); actions return a
:class:`concurrent.futures.Future` holding the daemon's result, or the exception saying why
the action was refused.
"""

from __future__ import annotations

import concurrent.futures
import logging
from typing import Any, Protocol

from rx90tui.config import Config
from rx90tui.control.feed import JointReading, LogLine, Snapshot
from rx90tui.protocols.p3_ihm import MoveOrder


class ConsoleBridge(Protocol):
    """The console's link to a daemon (see the module docstring)."""

    config: Config
    #: True: this console hosts the daemon (quit and hang-up stop the cell).
    hosts_daemon: bool
    #: True: every action is refused with a clear message (an observer's console).
    read_only: bool
    stop_reason: str | None

    @property
    def running(self) -> bool: ...

    #: An attached console's daemon went away: why, while it waits to attach again (None
    #: otherwise, and always for the console hosting the daemon).
    @property
    def gone(self) -> str | None: ...

    def start(self, timeout_s: float = 30.0) -> None: ...

    def stop(self, reason: str = "operator quit", timeout_s: float = 15.0) -> None: ...

    def snapshot(self) -> Snapshot | None: ...

    def latest_joints(self) -> JointReading | None: ...

    def joint_history(self, seconds: float) -> list[JointReading]: ...

    def log_since(self, seq: int) -> list[LogLine]: ...

    def note(self, message: str, level: int = logging.INFO) -> None: ...

    def set_param(self, name: str, value: int | float) -> concurrent.futures.Future[Any]: ...

    def toggle(self, name: str) -> concurrent.futures.Future[Any]: ...

    def operator_stop(self) -> concurrent.futures.Future[Any]: ...

    def clear_holds(self) -> concurrent.futures.Future[Any]: ...

    def set_platform(self, number: int, host: str, port: int) -> concurrent.futures.Future[Any]: ...

    def move(self, order: MoveOrder) -> concurrent.futures.Future[Any]: ...

    def reload_scene(self) -> concurrent.futures.Future[Any]: ...

    def start_recording(self, path: str | None = None) -> concurrent.futures.Future[Any]: ...

    def stop_recording(self) -> concurrent.futures.Future[Any]: ...

    def terminal_lost(self, why: str) -> None: ...
