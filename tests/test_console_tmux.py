"""The real console in a real terminal (tmux, 80×24, 256 colours), driven as over SSH.

``send-keys`` types, ``capture-pane`` reads the screen; the legacy side is real sockets. The
session ends the way an SSH drop does: the terminal goes away (tmux kills the pane, SIGHUP),
and the console must latch the ``terminal_lost`` hold and close the session cleanly.
"""

from __future__ import annotations

import shutil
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

    def screen(self) -> str:
        return self.run("capture-pane", "-p", "-t", "console")

    def keys(self, *keys: str) -> None:
        self.run("send-keys", "-t", "console", *keys)

    def wait_screen(self, text: str, timeout: float = 10.0) -> str:
        def shown() -> str | None:
            screen = self.screen()
            return screen if text in screen else None

        return wait_until(shown, timeout, f"{text!r} on screen")  # type: ignore[return-value]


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


def test_the_console_over_a_real_terminal(tmp_path: Path) -> None:
    ports = {name: free_port() for name in ("ihm", "dreams", "opto", "fob", "souris")}
    config = tmp_path / "rx90tui.toml"
    config.write_text(
        "".join(f"[platforms.{name}]\nport = {port}\n" for name, port in ports.items())
        + f"[igrip]\nport = {free_port()}\n"
    )
    record = tmp_path / "session.jsonl"
    tmux = Tmux()
    command = (
        f"cd {ROOT} && exec env PYTHONPATH={ROOT} TERM=screen-256color {sys.executable} -m rx90tui "
        f"--demo --config {config} --record {record}"
    )
    tmux.run("new-session", "-d", "-s", "console", "-x", "80", "-y", "24", command)
    try:
        pid = int(tmux.run("display-message", "-p", "-t", "console", "#{pane_pid}").strip())
        # the demo: the simulated Optotrak is selected and the arm follows it
        tmux.wait_screen("1 Parameters", timeout=20)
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
    text = wait_until(
        lambda: "terminal_lost" in record.read_text() and record.read_text(),
        10,
        "terminal_lost recorded",
    )
    assert "console terminal lost (SIGHUP)" in text  # type: ignore[operator]
    with pytest.raises(OSError):  # the legacy port is closed: the session ended cleanly
        socket.create_connection(("127.0.0.1", ports["ihm"]), timeout=1).close()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False
