"""The real console in a real terminal (tmux, 80×24, 256 colours), driven as over SSH.

``send-keys`` types, ``capture-pane`` reads the screen; the legacy side is real sockets. The
session ends the way an SSH drop does: the terminal goes away (tmux kills the pane, SIGHUP),
and the console must latch the ``terminal_lost`` hold and close the session cleanly.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from tests.conftest import free_port, wait_until

ROOT = Path(__file__).resolve().parents[1]
TMUX = shutil.which("tmux") or "/usr/bin/tmux"


class Tmux:
    """A private tmux server (its own socket), so no one else's sessions are touched."""

    def __init__(self) -> None:
        self.socket = f"rx90tui-test-{uuid.uuid4().hex[:8]}"

    def run(self, *args: str, check: bool = True) -> str:
        done = subprocess.run(
            [TMUX, "-L", self.socket, *args], capture_output=True, text=True, check=False
        )
        if check and done.returncode != 0:
            raise AssertionError(f"tmux {' '.join(args)}: {done.stderr}")
        return done.stdout

    def new_session(self, command: str) -> None:
        """The 80×24 session ``console`` running ``command``; its pane stays on the screen
        when the command ends, so that a failing test shows what it printed last."""
        self.run(
            "start-server", ";", "set-option", "-g", "remain-on-exit", "on", ";",
            "new-session", "-d", "-s", "console", "-x", "80", "-y", "24", command,
        )  # fmt: skip

    def screen(self) -> str:
        return self.run("capture-pane", "-p", "-t", "console")

    def keys(self, *keys: str) -> None:
        self.run("send-keys", "-t", "console", *keys)

    def wait_screen(self, text: str, timeout: float = 20.0) -> str:
        last = [""]

        def shown() -> str | None:
            last[0] = screen = self.screen()
            return screen if text in screen else None

        try:
            return wait_until(shown, timeout, f"{text!r} on screen")  # type: ignore[return-value]
        except AssertionError as exc:
            raise AssertionError(f"{exc}; the screen was:\n{last[0]}") from None


def ask_states(port: int) -> list[int]:
    """A legacy IHM client's ``1000``: the eight states."""
    with socket.create_connection(("127.0.0.1", port), timeout=3) as s:
        s.sendall(b"1000\n")
        data = b""
        while not data.endswith(b"\n"):
            chunk = s.recv(4096)
            if not chunk:
                break
            data += chunk
    return [int(v) for v in data.split()]


def demo_cell(tmp_path: Path) -> tuple[dict[str, int], Path, str]:
    """Free ports in a configuration file, a recording's path, and the console's command
    (``rx90tui --demo`` on them, as over SSH) to finish."""
    ports = {name: free_port() for name in ("ihm", "dreams", "opto", "fob", "souris")}
    config = tmp_path / "rx90tui.toml"
    config.write_text(
        "".join(f"[platforms.{name}]\nport = {port}\n" for name, port in ports.items())
        + f"[igrip]\nport = {free_port()}\n"
    )
    record = tmp_path / "session.jsonl"
    command = (
        f"cd {ROOT} && exec env PYTHONPATH={ROOT} TERM=screen-256color {sys.executable} -m rx90tui "
        f"--demo --config {config} --record {record}"
    )
    return ports, record, command


def test_the_console_over_a_real_terminal(tmp_path: Path) -> None:
    ports, record, command = demo_cell(tmp_path)
    tmux = Tmux()
    tmux.new_session(command)
    try:
        pid = int(tmux.run("display-message", "-p", "-t", "console", "#{pane_pid}").strip())
        # the demo: the simulated Optotrak is selected and the arm follows it
        tmux.wait_screen("1 Parameters", timeout=20)
        # drawn by a process of its own, the child of the one hosting the daemon
        (console,) = _console_processes(pid)
        tmux.wait_screen("site Optotrak", timeout=20)
        wait_until(lambda: ask_states(ports["ihm"])[4] == 1, 10, "Opto_Stat 1 in the 1000 reply")
        # the Status panel shows the same as the legacy side
        tmux.keys("3")
        screen = tmux.wait_screen("Opto_Stat       ● on")
        assert "SockListen_Stat ● on" in screen
        # a key changes the master site; the legacy side sees it at once
        tmux.keys("1")
        tmux.wait_screen("d DREAMS_Telem")
        tmux.keys("m")  # the site picker, then SiteM 1 (Flock of Birds: nothing listens there)
        tmux.wait_screen("press its digit")
        tmux.keys("1")
        tmux.wait_screen("site Flock of Birds")
        wait_until(
            lambda: ask_states(ports["ihm"])[4:6] in ([0, -1], [0, 0]), 10, "Opto_Stat 0 in 1000"
        )
        # the stop key latches a hold, shown above every panel
        tmux.keys("F9")
        tmux.wait_screen("HOLD operator_stop")
        tmux.keys("F10")
        wait_until(lambda: "HOLD operator_stop" not in tmux.screen(), 10, "hold cleared")
        assert record.exists()
    finally:
        # the terminal goes away, as when an SSH session drops: SIGHUP to the console
        tmux.run("kill-server", check=False)
    wait_until(lambda: not _alive(pid), 20, "the console to exit")
    wait_until(lambda: not _alive(console), 10, "the console's process to exit")
    text = wait_until(
        lambda: "terminal_lost" in record.read_text() and record.read_text(),
        10,
        "terminal_lost recorded",
    )
    assert "console terminal lost (SIGHUP)" in text  # type: ignore[operator]
    with pytest.raises(OSError):  # the legacy port is closed: the session ended cleanly
        socket.create_connection(("127.0.0.1", ports["ihm"]), timeout=1).close()


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except FileNotFoundError:
        return []


def _cmdline(pid: int) -> list[str]:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return [a.decode() for a in f.read().split(b"\0") if a]
    except FileNotFoundError:
        return []


def _console_processes(pid: int) -> list[int]:
    """The console processes (``attach --hosted-fd``) under ``pid``, at any depth."""
    found, todo = [], [pid]
    while todo:
        for child in _children(todo.pop()):
            if "--hosted-fd" in _cmdline(child):
                found.append(child)
            todo.append(child)
    return found


def _daemon_process(shell: int) -> int:
    """The ``rx90tui`` process (the one hosting the daemon) under the pane's shell."""
    (pid,) = [p for p in _children(shell) if "rx90tui" in _cmdline(p)]
    return pid


@pytest.mark.parametrize(
    "ending, options",
    [("quit", ""), ("SIGTERM", ""), ("quit", " --same-process"), ("console killed", "")],
)
def test_each_way_the_console_ends_stops_the_cell_and_both_processes_end(
    tmp_path: Path, ending: str, options: str
) -> None:
    """The console of ``rx90tui`` is a child process (with ``--same-process``, none); the
    process hosting the daemon stops the cell in the one stop order when the operator quits
    (``q`` ``y``: exit status 0, "operator quit") or when it gets SIGTERM (which it passes on
    to the console: status 0, "terminated (SIGTERM)"), and neither process outlives it. A
    console process that dies (SIGKILL) is a lost terminal: the ``terminal_lost`` hold is
    latched before the stop, and the status is 1."""
    ports, record, command = demo_cell(tmp_path)
    status = tmp_path / "status"
    # not exec'd: the shell writes the exit status
    command = command.replace(" && exec env ", " && env ")
    command += f"{options}; echo $? > {status}; sleep 60"
    tmux = Tmux()
    tmux.new_session(command)
    try:
        shell = int(tmux.run("display-message", "-p", "-t", "console", "#{pane_pid}").strip())
        tmux.wait_screen("site Optotrak", timeout=20)
        daemon = _daemon_process(shell)
        consoles = _console_processes(daemon)
        assert len(consoles) == (0 if options else 1)
        wait_until(lambda: ask_states(ports["ihm"])[4] == 1, 10, "the demo followed")
        if ending == "quit":
            tmux.keys("q")
            tmux.wait_screen("The daemon stops with it")
            tmux.keys("y")
        elif ending == "SIGTERM":
            os.kill(daemon, signal.SIGTERM)
        else:
            os.kill(consoles[0], signal.SIGKILL)
        wait_until(lambda: status.exists() and status.read_text().strip(), 20, "the exit")
        assert not _alive(daemon) and not any(_alive(c) for c in consoles)
        text = record.read_text()
        if ending == "console killed":
            assert status.read_text().strip() == "1"
            assert "terminal_lost" in text and "console terminal lost (console ended)" in text
        else:
            assert status.read_text().strip() == "0"
            expected = "operator quit" if ending == "quit" else "terminated (SIGTERM)"
            assert expected in text and "terminal_lost" not in text
        with pytest.raises(OSError):  # the legacy port is closed: the session ended cleanly
            socket.create_connection(("127.0.0.1", ports["ihm"]), timeout=1).close()
    finally:
        tmux.run("kill-server", check=False)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False
