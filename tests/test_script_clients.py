"""Issue 9 items 3 and 6: the script clients tell the truth, and the daemon keeps a log file.

``rx90tui ihm`` died with a ``ConnectionResetError`` traceback when the daemon refused it, and
exited 0 for a ``10`` line the daemon dropped; ``rx90tui dreams`` died the same way and, with
nothing listening, retried forever. Now: one line on stderr and a non-zero status.
"""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from tests.conftest import free_port
from tests.procs import Program, ports_config, rx90tui

SELECT_IHM = "10 0 1 3 1 0 0 0 0 0 1 0"


@pytest.fixture
def refusing_daemon(tmp_path: Path):
    """A headless daemon whose allow-lists let no loopback client in."""
    ports = {name: free_port() for name in ("ihm", "dreams")}
    cfg = ports_config(
        tmp_path / "refusing.toml",
        ports,
        '[daemon]\nihm_allow = ["127.0.0.2"]\ndreams_allow = ["127.0.0.2"]\n'
        "[params]\nDREAMS_Telem = 1\n",
    )
    daemon = Program("daemon", "--config", str(cfg))
    try:
        daemon.wait_line("daemon running")
        yield cfg
    finally:
        daemon.stop()


@pytest.fixture
def daemon(tmp_path: Path):
    ports = {name: free_port() for name in ("ihm", "dreams")}
    cfg = ports_config(tmp_path / "cell.toml", ports)
    log_file = tmp_path / "daemon.log"
    program = Program("daemon", "--config", str(cfg), "--log", str(log_file))
    try:
        program.wait_line("daemon running")
        yield cfg, program, log_file
    finally:
        program.stop()


def one_clear_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.mark.parametrize("line", ["1000", SELECT_IHM])
def test_ihm_refused_by_the_allow_list_exits_1_with_one_line(refusing_daemon, line) -> None:
    done = rx90tui("ihm", "--config", str(refusing_daemon), "--wait", "2", line)
    assert done.returncode == 1
    message = one_clear_line(done.stderr)
    assert message.startswith("rx90tui ihm: ") and ("closed" in message or "reset" in message)


def test_ihm_confirms_a_line_without_reply_only_once_the_daemon_answered(daemon) -> None:
    cfg, _, _ = daemon
    done = rx90tui("ihm", "--config", str(cfg), SELECT_IHM)
    assert done.returncode == 0 and done.stdout == "" and done.stderr == ""
    states = rx90tui("ihm", "--config", str(cfg), "1000")
    assert states.returncode == 0 and len(states.stdout.split()) == 8  # the eight states


def test_ihm_nothing_listening_exits_2() -> None:
    done = rx90tui("ihm", "--port", str(free_port()), "--wait", "1", "1000")
    assert done.returncode == 2
    assert "cannot connect" in one_clear_line(done.stderr)


def test_dreams_with_nothing_listening_gives_up_within_wait() -> None:
    # before, it retried forever: the run's timeout (generous, for a loaded machine) fails that
    done = rx90tui("dreams", "--port", str(free_port()), "--count", "1", "--wait", "1", timeout=30)
    assert done.returncode == 1
    assert "cannot connect" in one_clear_line(done.stderr)


def test_dreams_refused_exits_1_with_one_line(refusing_daemon) -> None:
    done = rx90tui("dreams", "--config", str(refusing_daemon), "--count", "1", "--wait", "2")
    assert done.returncode == 1
    assert "closed the connection" in one_clear_line(done.stderr)


def test_dreams_without_telemetry_says_so_within_wait(tmp_path: Path) -> None:
    ports = {name: free_port() for name in ("ihm", "dreams")}
    cfg = ports_config(tmp_path / "quiet.toml", ports, "[params]\nDREAMS_Telem = 0\n")
    daemon = Program("daemon", "--config", str(cfg))
    try:
        daemon.wait_line("daemon running")  # connected, but no line comes
        done = rx90tui("dreams", "--config", str(cfg), "--count", "1", "--wait", "1")
    finally:
        daemon.stop()
    assert done.returncode == 1
    assert "DREAMS_Telem" in one_clear_line(done.stderr)


def test_dreams_when_the_daemon_goes_away_exits_1(tmp_path: Path) -> None:
    ports = {name: free_port() for name in ("ihm", "dreams")}
    cfg = ports_config(tmp_path / "telem.toml", ports, "[params]\nDREAMS_Telem = 1\n")
    daemon = Program("daemon", "--config", str(cfg))
    client = None
    try:
        daemon.wait_line("daemon running")
        client = Program("dreams", "--config", str(cfg), "--wait", "10")
        daemon.wait_line(r"dreams 127\.0\.0\.1:\d+: connected")
        daemon.signal(signal.SIGTERM)
        assert daemon.wait(20) == 0
        assert client.wait(20) == 1
    finally:
        daemon.stop()
        if client is not None:
            client.stop()
    assert "the daemon closed the connection" in client.text and "Traceback" not in client.text


def test_the_daemon_writes_its_log_to_the_file_given(daemon) -> None:
    cfg, program, log_file = daemon
    assert rx90tui("ihm", "--config", str(cfg), SELECT_IHM).returncode == 0
    program.signal(signal.SIGTERM)
    assert program.wait(20) == 0
    text = log_file.read_text()
    assert "daemon running" in text and "daemon stopped" in text
    assert "ihm 127.0.0.1" in text  # the client's connection, as on stderr


def test_the_log_file_from_the_configuration_rotates(tmp_path: Path) -> None:
    log_file = tmp_path / "rotating.log"
    ports = {name: free_port() for name in ("ihm", "dreams")}
    cfg = ports_config(
        tmp_path / "cell.toml",
        ports,
        f'[daemon]\nlog_file = "{log_file}"\nlog_max_bytes = 10000\nlog_backups = 2\n',
    )
    daemon = Program("daemon", "--config", str(cfg))
    try:
        daemon.wait_line("daemon running")
        # each `10` line that changes a field logs the change: 40 changes a call (one
        # process, not one a line), a few calls for a rotation at 10 kB
        changes = ["10 0 0 3 1 0 0 0 0 0 1 0", SELECT_IHM] * 20  # DREAMS_Telem off, on
        for _ in range(25):
            assert rx90tui("ihm", "--config", str(cfg), SELECT_IHM, *changes).returncode == 0
            if Path(f"{log_file}.1").exists():
                break
    finally:
        daemon.stop()
    assert Path(f"{log_file}.1").exists() and log_file.stat().st_size <= 10000
    assert not Path(f"{log_file}.3").exists()


def test_an_unwritable_log_file_is_a_clear_configuration_error(tmp_path: Path) -> None:
    done = rx90tui("daemon", "--log", str(tmp_path / "no-such-dir" / "d.log"), timeout=30)
    assert done.returncode == 2
    assert "cannot open the log file" in one_clear_line(done.stderr)
