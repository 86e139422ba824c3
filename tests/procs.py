"""The program as an operator runs it: ``python -m rx90tui …`` in a subprocess, its stderr read
by a thread so that a line that never comes fails a test (with what came) instead of hanging it."""

from __future__ import annotations

import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path


def rx90tui(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    """Run a command to its end; its output as text."""
    return subprocess.run(
        [sys.executable, "-m", "rx90tui", *args], capture_output=True, text=True, timeout=timeout
    )


def ports_config(path: Path, ports: dict[str, int], extra: str = "") -> Path:
    """A configuration file with these platform ports (and ``extra`` TOML before them)."""
    path.write_text(extra + "".join(f"[platforms.{n}]\nport = {p}\n" for n, p in ports.items()))
    return path


def legacy_port(cfg: Path, platform: str) -> int:
    """The port ``platform`` (``ihm``, ``dreams``) has in a file :func:`ports_config` wrote."""
    return int(tomllib.loads(cfg.read_text())["platforms"][platform]["port"])


def _lines(sock: socket.socket):
    with sock.makefile("rb") as stream:
        for raw in stream:
            yield raw.decode("ascii", "replace").rstrip("\r\n")


def ask_states(cfg: Path, timeout: float = 10) -> list[str]:
    """The ``1000`` reply's values, asked over a plain socket: a test polling the states asks
    many times, and each ``rx90tui ihm`` costs a start-up (about 1 s of CPU importing
    Pinocchio); ``rx90tui ihm`` itself is tested in test_script_clients."""
    with socket.create_connection(("127.0.0.1", legacy_port(cfg, "ihm")), timeout) as sock:
        sock.sendall(b"1000\n")
        for line in _lines(sock):
            if not line.startswith("TM "):  # telemetry lines may come first
                return line.split()
    raise AssertionError("the daemon closed the IHM connection before its 1000 reply")


def telemetry_lines(cfg: Path, count: int, timeout: float = 10) -> list[str]:
    """``count`` DREAMS telemetry lines over a plain socket (as :func:`ask_states`, for polls)."""
    lines: list[str] = []
    with socket.create_connection(("127.0.0.1", legacy_port(cfg, "dreams")), timeout) as sock:
        for line in _lines(sock):
            lines.append(line)
            if len(lines) == count:
                return lines
    raise AssertionError(f"the daemon closed the DREAMS connection after {len(lines)} lines")


class Program:
    """A long-running command (``rx90tui daemon``, ``site-sim``…) with its stderr lines."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "rx90tui", *args],
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self._queue.put(line)
        self._queue.put(None)  # end of output

    def wait_line(self, pattern: str, timeout: float = 30) -> str:
        """The next line matching ``pattern`` (regular expression); AssertionError naming what
        came if none comes within ``timeout`` s or the program ends first."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                line = self._queue.get(timeout=max(0.0, left))
            except queue.Empty:
                line = None
                left = -1.0
            if line is None:
                ended = "the program ended" if left >= 0 else f"{timeout:g} s passed"
                raise AssertionError(
                    f"no line matching {pattern!r} ({ended}) in:\n{''.join(self.lines)}"
                )
            self.lines.append(line)
            if re.search(pattern, line):
                return line

    def wait_lines(self, *patterns: str, timeout: float = 30) -> list[str]:
        """Lines matching every one of ``patterns``, in whatever order they come (one line
        each, the first that matches); AssertionError as :meth:`wait_line`."""
        deadline = time.monotonic() + timeout
        found: dict[str, str] = {}
        for line in self.lines:
            for pattern in patterns:
                if pattern not in found and re.search(pattern, line):
                    found[pattern] = line
        while len(found) < len(patterns):
            left = max(0.0, deadline - time.monotonic())
            line = self.wait_line("|".join(f"(?:{p})" for p in patterns if p not in found), left)
            for pattern in patterns:
                if pattern not in found and re.search(pattern, line):
                    found[pattern] = line
        return [found[p] for p in patterns]

    def signal(self, sig: int = signal.SIGTERM) -> float:
        """Send ``sig``; returns the monotonic time it was sent."""
        t = time.monotonic()
        self.proc.send_signal(sig)
        return t

    def wait(self, timeout: float = 30) -> int:
        """Wait for the program to end; every line is read by then."""
        code = self.proc.wait(timeout)
        self._reader.join(timeout)
        while True:
            try:
                line = self._queue.get_nowait()
            except queue.Empty:
                break
            if line is not None:
                self.lines.append(line)
        return code

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def stop(self) -> None:
        """End it whatever it is doing (a test's clean-up)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
