"""The tracker drivers as an operator runs them: ``rx90tui fob-sim`` + ``rx90tui fob``,
``rx90tui spnav-sim`` + ``rx90tui spacemouse``, each followed by ``rx90tui daemon`` with
``SiteM`` set to it — the simulated arm moves (telemetry through ``rx90tui dreams``)."""

from __future__ import annotations

import re
import socket
from pathlib import Path

import pytest

from rx90tui.commands import main
from rx90tui.protocols.p1_site import parse_pose_line
from tests.conftest import free_port
from tests.procs import Program, ports_config, rx90tui


def read_lines(port: int, count: int) -> list[str]:
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        data = b""
        while data.count(b"\n") < count:
            chunk = s.recv(4096)
            assert chunk, "the driver closed the connection"
            data += chunk
    return data.decode().splitlines()[:count]


def start_fob(tmp_path: Path, port: int, save: Path | None = None) -> tuple[Program, Program]:
    link = tmp_path / "ttyFOB"
    sim = Program("fob-sim", "--rate", "100", "--link", str(link))
    sim.wait_line("an emulated Bird")
    args = ["fob", "--device", str(link), "--port", str(port)]
    fob = Program(*args, *(["--save", str(save)] if save else []))
    fob.wait_line("POSITION/ANGLES stream requested")
    return sim, fob


def test_fob_streams_p1_saves_it_and_says_when_the_bird_is_gone(tmp_path: Path) -> None:
    port = free_port()
    save = tmp_path / "fob.p1"
    sim, fob = start_fob(tmp_path, port, save)
    try:
        lines = read_lines(port, 30)
        samples = [parse_pose_line(x) for x in lines]
        assert all(abs(s.x - 0.3) < 0.2 and abs(s.y) < 0.2 for s in samples)
        sim.stop()  # the Bird is unplugged: the driver says so and keeps running
        fob.wait_line(r"WARNING.*fob: .*(unplugged|cannot open|silent)", timeout=20)
        assert fob.proc.poll() is None
    finally:
        fob.stop()
        sim.stop()
    saved = save.read_text().splitlines()
    # the file holds every line streamed, from before this client connected too: the client's
    # lines are one stretch of it, in order
    assert lines[0] in saved, "the first line the client got is not in the save file"
    first = saved.index(lines[0])
    assert saved[first : first + len(lines)] == lines


def test_a_missing_device_is_said_and_the_driver_keeps_running(tmp_path: Path) -> None:
    fob = Program("fob", "--device", str(tmp_path / "nothing"), "--port", str(free_port()))
    try:
        fob.wait_line(r"WARNING.*cannot open .*nothing: No such file or directory \(not there")
        assert fob.proc.poll() is None
    finally:
        fob.stop()
    assert fob.proc.returncode == 0


def test_bad_arguments_are_refused_with_the_reason() -> None:
    out = rx90tui("spacemouse", "--spnav", "/nonexistent", "--axes", "x,y,q,rx,ry,rz")
    assert out.returncode == 2 and "unknown puck axis 'q'" in out.stderr
    out = rx90tui("fob", "--device", "/dev/null", "--range", "48")
    assert out.returncode == 2 and "invalid choice" in out.stderr


@pytest.mark.parametrize("driver", ["fob", "spacemouse"])
def test_the_daemon_follows_the_driver_and_the_arm_moves(tmp_path: Path, driver: str) -> None:
    site = "fob" if driver == "fob" else "souris"
    ports = {name: free_port() for name in ("ihm", "dreams", site)}
    sitem = 1 if driver == "fob" else 2
    cfg = ports_config(
        tmp_path / "cell.toml",
        ports,
        f"[params]\nSiteM = {sitem}\nRobotRX90 = 1\nDREAMS_Telem = 1\n",
    )
    procs: list[Program] = []
    try:
        if driver == "fob":
            procs += start_fob(tmp_path, ports[site])
        else:
            sock = tmp_path / "spnav.sock"
            sim = Program("spnav-sim", "--socket", str(sock))
            procs.append(sim)
            sim.wait_line("spacenavd stand-in")
            mouse = Program("spacemouse", "--spnav", str(sock), "--config", str(cfg))
            procs.append(mouse)
            mouse.wait_line(r"spacemouse: .*spnav.sock open")
        daemon = Program("daemon", "--config", str(cfg))
        procs.append(daemon)
        # the site may connect before or after the start line: either order
        daemon.wait_lines("daemon running", r"site (FoB|Souris) .*(connected|up)", timeout=30)
        lines = rx90tui("dreams", "--config", str(cfg), "--count", "150").stdout.splitlines()
        joints = {line.split(" ", 4)[4] for line in lines}
        assert len(joints) > 10, f"the arm did not move: {sorted(joints)[:3]}"
    finally:
        for p in reversed(procs):
            p.stop()
    assert not any(re.search(r"Traceback", p.text) for p in procs), [p.text for p in procs]


def test_every_tracker_command_has_help(capsys: pytest.CaptureFixture[str]) -> None:
    """In-process, from the program's ``main`` (test_cli_daemon runs the program's own)."""
    for command in ("fob", "spacemouse", "fob-sim", "spnav-sim"):
        with pytest.raises(SystemExit) as exited:
            main([command, "--help"])
        assert exited.value.code == 0 and "usage: rx90tui " in capsys.readouterr().out, command
