"""Issue 18 point 8: a recording started from an attached console went into the daemon's
working directory (a git checkout, or ``/`` under the shipped unit). Without ``[record]
directory`` it goes into the XDG data directory, or the service's ``StateDirectory=``."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from tests.conftest import free_port
from tests.procs import Program, ports_config

UNIT = Path(__file__).resolve().parent.parent / "config" / "rx90tui.service"


def record_from_a_console(control: Path, name: str) -> str:
    """What an attached console does: hello, then ``start_recording`` with a bare name;
    the daemon's answer (the file's path)."""
    with socket.socket(socket.AF_UNIX) as s:
        s.settimeout(30)
        s.connect(str(control))
        s.sendall(b'{"t": "hello", "name": "test", "read_only": false}\n')
        do = {"t": "do", "id": 1, "op": "start_recording", "args": {"path": name}}
        s.sendall(json.dumps(do).encode() + b"\n")
        with s.makefile("rb") as lines:
            for line in lines:
                message = json.loads(line)
                if message.get("t") == "done" and message.get("id") == 1:
                    assert message["ok"], message
                    return message["result"]
    raise AssertionError("the daemon closed without answering")


@pytest.mark.parametrize("service", [False, True], ids=["xdg", "state-directory"])
def test_a_consoles_recording_goes_to_the_data_directory_never_the_working_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, own_control_socket: str, service: bool
) -> None:
    checkout = tmp_path / "checkout"
    checkout.mkdir()
    monkeypatch.chdir(checkout)  # the daemon runs from here, as from a git checkout
    state = tmp_path / "var-lib-rx90tui"
    if service:  # what systemd gives the unit for StateDirectory=rx90tui
        state.mkdir()
        monkeypatch.setenv("STATE_DIRECTORY", str(state))
        assert "StateDirectory=rx90tui" in UNIT.read_text().splitlines()
    expected = (
        state if service else Path(own_control_socket) / "data" / "rx90tui" / "sessions"
    ) / "run1.jsonl"
    ports = {name: free_port() for name in ("ihm", "dreams")}
    cfg = ports_config(tmp_path / "ports.toml", ports)
    daemon = Program("daemon", "--config", str(cfg))
    try:
        line = daemon.wait_line(r"control socket: (\S+)")
        control = Path(line.split("control socket: ")[1].split()[0])
        daemon.wait_line("daemon running")
        assert record_from_a_console(control, "run1.jsonl") == str(expected)
        daemon.wait_line(rf"recording to {expected}")
    finally:
        daemon.stop()
    assert expected.stat().st_size > 0 and not list(checkout.iterdir())
