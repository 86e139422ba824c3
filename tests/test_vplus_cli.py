"""The real-arm backends as an operator runs them: ``rx90tui vplus-sim`` and ``rx90tui daemon
--robot vplus --device PTY``, driven from the legacy port with ``rx90tui ihm``; the console's
``--robot`` arguments."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from rx90tui.commands import build_parser, main
from rx90tui.commands.cell import load_with_robot
from tests.conftest import free_port, wait_until
from tests.procs import Program, ask_states, ports_config, rx90tui, telemetry_lines


def states(cfg: Path) -> list[str]:
    out = rx90tui("ihm", "--config", str(cfg), "1000")
    assert out.returncode == 0, out
    return out.stdout.split()


def wait_states(cfg: Path, check, timeout: float, what: str) -> list[str]:
    """Poll the legacy states (over a socket: no program start-up per poll) until ``check``."""
    deadline = time.monotonic() + timeout
    values = ask_states(cfg)
    while not check(values):
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: never within {timeout:g} s; states {values}")
        time.sleep(0.05)  # a poll's interval, not a wait for the condition
        values = ask_states(cfg)
    return values


def telemetry_joints(cfg: Path) -> list[float]:
    """The joints of the next DREAMS line (over a socket, as :func:`wait_states`)."""
    body = telemetry_lines(cfg, 1)[0].strip().split(" ", 4)[4].rstrip(";")
    return [float(v) for v in body.split(",")]


@pytest.fixture
def vplus_cell(tmp_path: Path):
    sim = Program("vplus-sim", "--baud", "115200", "--power-press", "0.1")
    daemon = None
    try:
        line = sim.wait_line(r"emulated V\+ controller on ")
        device = line.split(" on ", 1)[1].split(" ", 1)[0]
        ports = {name: free_port() for name in ("ihm", "dreams")}
        extra = "[robot]\npoll_period_s = 0.05\n[arm]\nmax_move_duration_s = 60.0\n"
        cfg = ports_config(tmp_path / "cell.toml", ports, extra)
        daemon = Program("daemon", "--robot", "vplus", "--device", device, "--config", str(cfg))
        daemon.wait_line("daemon running")
        yield sim, daemon, cfg
    finally:
        if daemon is not None:
            daemon.stop()
        sim.stop()


def test_a_move_order_from_the_legacy_port_moves_the_emulated_controller(vplus_cell) -> None:
    sim, daemon, cfg = vplus_cell
    # SPEC §6: a real backend starts with RobotRX90 = 0 and the arm unpowered
    assert states(cfg)[0] == "0"
    # DREAMS_Telem = 1, SiteM = 3 (the IHM), RobotRX90 = 1: the daemon powers and calibrates the controller
    assert rx90tui("ihm", "--config", str(cfg), "10 0 1 3 1 0 0 0 0 0 1 0").returncode == 0
    wait_states(cfg, lambda v: v[0] == "1", 30.0, "RX90_Stat 1")
    daemon.wait_line("V\\+ controller ready", 10.0)
    target = [0.2, -0.9, 2.2, 0.1, 0.9, 0.1]
    order = "10000 0 " + " ".join(f"{v:.6f}" for v in target) + " 1.0"
    assert rx90tui("ihm", "--config", str(cfg), order).returncode == 0
    # telemetry carries the measured joints, read back from the emulator with `where`
    deadline = time.monotonic() + 30.0
    joints = telemetry_joints(cfg)
    while max(abs(a - b) for a, b in zip(joints, target, strict=True)) > 1e-3:
        assert time.monotonic() < deadline, f"the arm never reached {target}: at {joints}"
        joints = telemetry_joints(cfg)
    # released: power off on the controller, RX90_Stat 0
    assert rx90tui("ihm", "--config", str(cfg), "10 0 1 3 0 0 0 0 0 0 1 0").returncode == 0
    wait_states(cfg, lambda v: v[0] == "0", 30.0, "RX90_Stat 0 after the release")
    daemon.wait_line("power off", 10.0)
    assert "Traceback" not in daemon.text + sim.text


def test_vplus_sim_stops_cleanly_on_sigterm() -> None:
    sim = Program("vplus-sim")
    try:
        sim.wait_line(r"emulated V\+ controller on /dev/")
        sim.signal()
        assert sim.wait(20) == 0
        assert "stopping" in sim.text and "Traceback" not in sim.text
    finally:
        sim.stop()


def test_the_console_takes_the_robot_arguments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = build_parser()
    args = parser.parse_args(["--robot", "vplus", "--device", "/dev/ttyS0", "--baud", "38400"])
    assert args.command is None and args.robot == "vplus"
    config = load_with_robot(args)
    assert (config.robot.backend, config.robot.device, config.robot.baud) == (
        "vplus",
        "/dev/ttyS0",
        38400,
    )
    # a bad baud rate is a configuration error naming the key, exit status 2, no traceback
    # (in-process, from the program's main: an exception would fail the test)
    assert main(["--robot", "vplus", "--device", "/dev/ttyS0", "--baud", "1234"]) == 2
    assert "--baud (robot.baud): must be one of" in capsys.readouterr().err
    # ... naming the option, not a configuration file that does not say it
    cell = tmp_path / "cell.toml"
    cell.write_text("[robot]\nbackend = 'vplus'\ndevice = '/dev/ttyS0'\n")
    assert main(["--config", str(cell), "--baud", "1234"]) == 2
    err = capsys.readouterr().err
    assert "--baud (robot.baud): must be one of" in err and "cell.toml" not in err
    cell.write_text("[robot]\nbackend = 'vplus'\ndevice = '/dev/ttyS0'\nbaud = 1234\n")
    assert main(["--config", str(cell)]) == 2
    assert "cell.toml: robot.baud: must be one of" in capsys.readouterr().err  # the file's
    assert main(["--robot", "vplus"]) == 2
    assert "robot.device" in capsys.readouterr().err


def test_a_new_operators_first_session_on_vplus_sim_with_a_link_no_echo_and_lf(
    tmp_path: Path,
) -> None:
    """Issue 17 (done when): ``vplus-sim --link`` + ``--robot vplus --device LINK``: power on,
    a 6 s joint move that ends when the controller says so, a second one (12 s) stopped on
    the way (the clutch from the legacy port), and no fault in the log; a restarted emulator keeps
    the link's name."""
    link = tmp_path / "rx90-tty"
    args = ("--baud", "38400", "--power-press", "0.1", "--no-echo", "--lf", "--link", str(link))
    sim = Program("vplus-sim", *args)
    daemon = None
    try:
        sim.wait_line(r"emulated V\+ controller on ")
        assert link.is_symlink()
        ports = {name: free_port() for name in ("ihm", "dreams")}
        extra = "[robot]\npoll_period_s = 0.1\n[arm]\nmax_move_duration_s = 60.0\n"
        cfg = ports_config(tmp_path / "cell.toml", ports, extra)
        daemon = Program("daemon", "--robot", "vplus", "--device", str(link), "--config", str(cfg))
        daemon.wait_line("daemon running")
        assert rx90tui("ihm", "--config", str(cfg), "10 0 1 3 1 0 0 0 0 0 1 0").returncode == 0
        wait_states(cfg, lambda v: v[0] == "1", 30.0, "RX90_Stat 1")
        # J1 +68° at the monitor speed (10 % of its VMAX): about 6 s on the controller
        start = telemetry_joints(cfg)
        target = [start[0] + 1.18, *start[1:]]
        order = "10000 0 " + " ".join(f"{v:.6f}" for v in target) + " 1.0"
        assert rx90tui("ihm", "--config", str(cfg), order).returncode == 0
        line = daemon.wait_line(r"move #\d+ finished", 30.0)
        took = float(line.split("the controller took ", 1)[1].split(" s", 1)[0])
        assert took > 5.0  # the controller's time, not the 1 s asked for
        # the joints the V+ terminal reports once the move is over (its next `where`: the
        # telemetry may still show those measured before the move for a poll period)
        wait_until(
            lambda: (
                max(abs(a - b) for a, b in zip(telemetry_joints(cfg), target, strict=True)) < 1e-3
            ),
            10.0,
            "the measured joints at the move's target",
        )
        # a second move, stopped half-way by the clutch (Susp = 1): Ctrl-C, then abort
        back = [start[0] - 1.26, *start[1:]]  # 140° of J1: about 12 s on the controller
        order = "10000 0 " + " ".join(f"{v:.6f}" for v in back) + " 1.0"
        assert rx90tui("ihm", "--config", str(cfg), order).returncode == 0
        daemon.wait_line(r"reply deadline", 10.0)
        # the clutch as soon as the move is under way: the ~12 s move is then stopped on its way
        assert rx90tui("ihm", "--config", str(cfg), "10 0 1 3 1 0 0 0 1 0 1 0").returncode == 0
        daemon.wait_line(r"move #\d+ stopped after", 10.0)
        # where it stopped, once measured (until then the telemetry shows the first target)
        stopped = wait_until(
            lambda: (joints := telemetry_joints(cfg))[0] < target[0] - 1e-3 and joints,
            10.0,
            "the joints measured where the move stopped",
        )
        assert back[0] + 0.1 < stopped[0] < target[0], (stopped, back, target)  # on its way
        text = daemon.text
        assert "ERROR" not in text and "Traceback" not in text + sim.text
        # a restarted emulator keeps the name
        sim.stop()
        sim = Program("vplus-sim", *args)
        sim.wait_line(r"emulated V\+ controller on ")
        assert link.is_symlink() and Path(os.readlink(link)).exists()
    finally:
        if daemon is not None:
            daemon.stop()
        sim.stop()
