"""The headless daemon as an operator runs it: `rx90tui daemon --demo`, `rx90tui dreams`,
`rx90tui ihm`, `rx90tui site-sim`, and a clean stop on SIGTERM."""

from __future__ import annotations

import logging
import re
import signal
import threading
import time
from pathlib import Path

import pytest

from rx90tui.commands import main
from rx90tui.commands.common import setup_logging
from tests.conftest import free_port, wait_until
from tests.procs import Program, ask_states, ports_config, rx90tui

TELEMETRY = re.compile(r"^TM TmPacket Telemetrie \d+\.\d{6}( -?\d+\.\d{6},){5} -?\d+\.\d{6};$")


@pytest.fixture
def demo_daemon(tmp_path: Path):
    ports = {name: free_port() for name in ("ihm", "dreams", "opto")}
    cfg = ports_config(tmp_path / "ports.toml", ports)
    daemon = Program("daemon", "--demo", "--config", str(cfg))
    try:
        daemon.wait_line("daemon running")
        yield daemon, cfg, ports
    finally:
        daemon.stop()


def test_demo_telemetry_states_and_teleoperation_over_the_legacy_tools(demo_daemon) -> None:
    _, cfg, _ = demo_daemon
    out = rx90tui("dreams", "--config", str(cfg), "--count", "3")
    lines = out.stdout.splitlines()
    assert out.returncode == 0 and len(lines) == 3 and all(TELEMETRY.match(x) for x in lines), out
    states = rx90tui("ihm", "--config", str(cfg), "1000")
    values = states.stdout.split()
    assert states.returncode == 0 and len(values) == 8, states
    assert values[0] == "1" and values[1] == "0"  # RX90_Stat on; DREAMS_Stat 0: our display left
    # select the simulated Optotrak: the site connects and the states say so
    sel = rx90tui("ihm", "--config", str(cfg), "10 0 1 0 1 0 0 0 0 0 1 0", "1000")
    assert sel.returncode == 0
    # polled over a socket: a start-up of `rx90tui ihm` a poll would cost 1 s of CPU each
    wait_until(
        lambda: (v := ask_states(cfg))[4] == "1" and v[7] == "1",  # Opto_Stat, SockListen_Stat
        10,
        "the simulated site connected (Opto_Stat and SockListen_Stat 1)",
    )
    # the arm follows the simulated tracker: telemetry joints change
    lines = rx90tui("dreams", "--config", str(cfg), "--count", "60").stdout.splitlines()
    first, last = lines[0].split(" ", 4)[4], lines[-1].split(" ", 4)[4]
    assert first != last


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_the_daemon_cleanly(demo_daemon, sig) -> None:
    daemon, _, ports = demo_daemon
    daemon.signal(sig)
    assert daemon.wait(20) == 0
    assert "daemon stopped" in daemon.text and "Traceback" not in daemon.text
    import socket

    with pytest.raises(OSError), socket.create_connection(("127.0.0.1", ports["ihm"]), timeout=2):
        pass  # the port is closed


def test_the_daemon_ends_without_nanobinds_leak_report(demo_daemon) -> None:
    """Issue 18 point 18: Ruckig's objects frozen by the quiet gc policy outlived the
    interpreter, and nanobind printed "leaked N instances … N functions" at exit. Engaged on
    the demo's site (Ruckig streaming the arm), then SIGTERM: the stderr ends clean."""
    daemon, cfg, _ = demo_daemon
    assert rx90tui("ihm", "--config", str(cfg), "10 0 1 0 1 0 0 0 0 0 1 0").returncode == 0
    daemon.wait_line(r"teleoperation engaged", timeout=30)
    daemon.signal(signal.SIGTERM)
    assert daemon.wait(30) == 0
    assert "daemon stopped" in daemon.text
    assert "leaked" not in daemon.text and "nanobind" not in daemon.text, daemon.text[-2000:]


def test_the_daemon_log_names_each_source_once(tmp_path: Path) -> None:
    """Issue 9: ``rx90tui.ihm: ihm: listening`` and ``site site Opto …: connected``."""
    ports = {name: free_port() for name in ("ihm", "dreams", "opto")}
    cfg = ports_config(tmp_path / "ports.toml", ports)
    daemon = Program("daemon", "--demo", "--config", str(cfg))
    try:
        daemon.wait_line("daemon running")
        # an IHM client connects and selects the simulated Optotrak: the site connects
        assert rx90tui("ihm", "--config", str(cfg), "10 0 1 0 1 0 0 0 0 0 1 0").returncode == 0
        daemon.wait_line(r"Opto .*: connected")
    finally:
        daemon.stop()
        daemon.wait()
    lines = daemon.lines
    text = "".join(lines)
    assert re.search(rf"rx90tui\.ihm: listening on 127\.0\.0\.1:{ports['ihm']}$", text, re.M)
    assert re.search(rf"rx90tui\.events: site Opto 127\.0\.0\.1:{ports['opto']}: connected", text)
    assert re.search(r"rx90tui\.events: ihm 127\.0\.0\.1:\d+: connected", text)
    # no line says its source twice: "rx90tui.ihm: ihm:", "site site", "ihm ihm"
    doubled = [
        line
        for line in lines
        if re.search(r"rx90tui\.(\w+): \1:", line) or re.search(r"\b([A-Za-z]+) \1\b", line)
    ]
    assert not doubled, doubled


def test_ihm_client_reports_a_daemon_that_is_not_there() -> None:
    out = rx90tui("ihm", "--port", str(free_port()), "1000")
    assert out.returncode == 2 and "cannot connect" in out.stderr


def test_site_sim_streams_p1_lines() -> None:
    import socket

    port = free_port()
    site = Program("site-sim", "opto", "--port", str(port), "--rate", "200")
    try:
        site.wait_line("simulated master site")
        with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
            data = b""
            while data.count(b"\n") < 20:
                data += s.recv(4096)
        from rx90tui.protocols.p1_site import parse_pose_line

        samples = [parse_pose_line(x) for x in data.decode().splitlines()[:20]]
        times = [p.site_time for p in samples]
        assert all(b > a for a, b in zip(times, times[1:], strict=False))
        assert all(abs(p.x) < 0.2 and abs(p.y) < 0.2 and abs(p.z) < 0.2 for p in samples)
    finally:
        site.stop()


def test_every_command_has_help(capsys: pytest.CaptureFixture[str]) -> None:
    """The program once (``python -m rx90tui --help``: every command module imports); each
    command's help in-process, from the same ``main`` (a program start-up each cost 1-2 s)."""
    out = rx90tui("--help")
    assert out.returncode == 0 and "usage:" in out.stdout, out.stderr
    for args in (["daemon"], ["site-sim"], ["ihm"], ["dreams"], ["kin"], ["replay"], ["session"]):
        with pytest.raises(SystemExit) as exited:
            main([*args, "--help"])
        assert exited.value.code == 0 and "usage: rx90tui " in capsys.readouterr().out, args


def test_kin_commands_through_the_main_program() -> None:
    """`rx90tui kin …` runs the kinematics, not the console."""
    fk = rx90tui("kin", "fk", "--deg", "0", "-90", "90", "0", "0", "0", "--json", timeout=60)
    assert fk.returncode == 0, fk.stderr
    import json

    pose = json.loads(fk.stdout)
    assert abs(pose["position_m"][2] - 0.985) < 1e-9  # READY: straight up, 985 mm
    ik = rx90tui("kin", "ik", "0.5", "0.1", "0.4", "3.1416", "0", "0", "--json", timeout=60)
    assert ik.returncode == 0, ik.stderr
    assert json.loads(ik.stdout)
    far = rx90tui("kin", "ik", "3", "0", "0", "0", "0", "0", timeout=60)
    assert far.returncode == 1 and "reach" in far.stderr  # the reason there is none


def test_a_site_down_at_start_says_why_at_warning(tmp_path: Path) -> None:
    """The headless log used to show only ``Opto_Stat: 0 -> -1`` at INFO."""
    ports = {name: free_port() for name in ("ihm", "dreams", "opto")}
    cfg = ports_config(tmp_path / "down.toml", ports, "[params]\nSiteM = 0\nRobotRX90 = 0\n")
    daemon = Program("daemon", "--config", str(cfg))
    try:
        line = daemon.wait_line("cannot connect")
        assert "WARNING" in line and "site Opto" in line and "connection refused" in line
        assert f"127.0.0.1:{ports['opto']}" in line
    finally:
        daemon.stop()


@pytest.mark.parametrize(
    "args",
    [
        ["site-sim", "opto", "--port", "99999"],
        ["fob", "--device", "/dev/null", "--port", "99999"],
        ["spacemouse", "--port", "70000"],
        ["optotrak", "--simulate", "--port", "99999"],
        ["stream-sim", "--port", "-1"],
        ["ihm", "--port", "99999", "1000"],
        ["dreams", "--port", "abc"],
        ["daemon", "--robot", "stream", "--port", "99999"],
    ],
    ids=lambda a: a[0],
)
def test_a_bad_port_is_one_clear_line_never_a_traceback(args: list[str]) -> None:
    """A port out of 0..65535 reached ``bind()`` and died with an ``OverflowError``."""
    done = rx90tui(*args, timeout=30)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    assert "port" in done.stderr.strip().splitlines()[-1]


def test_a_driver_names_itself_once_in_its_log(tmp_path: Path) -> None:
    """``rx90tui.drivers.fob: fob: …`` said the driver twice (issue 9's doubled prefixes)."""
    fob = Program("fob", "--device", str(tmp_path / "no-such-tty"), "--port", "0")
    try:
        fob.wait_line(r"WARNING .*cannot open", timeout=20)
    finally:
        fob.stop()
        fob.wait()
    doubled = [line for line in fob.lines if re.search(r"rx90tui\.drivers\.(\w+): \1:", line)]
    assert not doubled and "stopped after" in fob.text, fob.text


class StalledStream:
    """A stderr whose reader has stopped (a full pipe, a stuck terminal): writes wait."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.lines: list[str] = []

    def write(self, text: str) -> int:
        self.release.wait(5.0)  # bounded: a blocking logger fails the test, never hangs it
        self.lines.append(text)
        return len(text)

    def flush(self) -> None:
        pass


def test_a_log_line_never_waits_for_a_stalled_stderr_or_log_file(tmp_path: Path) -> None:
    """Issue 21: the daemon's loop logs (a connection, a hold, a rejected line); the commands'
    logging only queues each line, and a thread of its own writes stderr and the log file."""
    stream = StalledStream()
    log_file = tmp_path / "daemon.log"
    try:
        setup_logging(False, stream, log_file=log_file)  # type: ignore[arg-type]
        logging.getLogger("rx90tui.events").warning("site Opto 127.0.0.1:5001: connected")
        assert not stream.lines, "the log call waited for stderr"
        stream.release.set()  # the reader is back: the line comes, on both outputs
        deadline = time.monotonic() + 10
        while "rx90tui.events: site Opto" not in log_file.read_text() or not stream.lines:
            assert time.monotonic() < deadline, "the log line was never written"
            time.sleep(0.01)
        assert "site Opto 127.0.0.1:5001: connected" in "".join(stream.lines)
    finally:
        stream.release.set()  # (the logging as it was comes back with the own_logging fixture)


def test_the_demo_hint_selects_the_site_on_this_daemon(tmp_path: Path) -> None:
    """Issue 18 point 16: the hint dropped ``--config`` (copying it targeted port 7031, maybe
    someone else's daemon) and always selected the Optotrak. Copied as printed, it selects
    the demo's site on the daemon that printed it."""
    import shlex
    import subprocess
    import sys

    ports = {name: free_port() for name in ("ihm", "dreams", "fob")}
    cfg = ports_config(tmp_path / "ports.toml", ports, '[demo]\nsite = "fob"\n')
    daemon = Program("daemon", "--demo", "--config", str(cfg))
    try:
        line = daemon.wait_line(r"demo: simulated fob site .* select it with: ")
        command = shlex.split(line.split("select it with: ", 1)[1])
        assert command[:3] == ["rx90tui", "ihm", "--config"] and command[3] == str(cfg)
        assert command[4].split()[3] == "1"  # SiteM 1: the Flock of Birds
        done = subprocess.run(
            [sys.executable, "-m", "rx90tui", *command[1:]],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 0, done.stderr
        daemon.wait_line(r"SiteM: 3 -> 1")
    finally:
        daemon.stop()
