"""``--robot stream``: the TCP setpoint stream to a real-time controller, against its stand-in
(:class:`~rx90tui.sim.stream_sim.StreamControllerSim`) over real sockets on 127.0.0.1: one
line per control cycle within the limits, measured joints read back, silence and a dropped
connection as faults with a hold, reconnection with backoff, and the program as run."""

from __future__ import annotations

import numpy as np
import pytest

from rx90tui.arm.robot import JointState
from rx90tui.arm.settings import ArmSettings
from rx90tui.clock import MonotonicClock
from rx90tui.config import parse_config
from rx90tui.errors import ConfigError
from rx90tui.protocols.p3_ihm import MOVE_JOINTS, MoveOrder
from rx90tui.robots.errors import RobotLinkError
from rx90tui.robots.settings import RobotSettings
from rx90tui.robots.stream import StreamRobot, format_setpoint, parse_measured
from rx90tui.sim.stream_sim import StreamControllerSim
from tests.conftest import free_port, make_config, wait_for
from tests.procs import Program, ports_config, rx90tui

ARM = ArmSettings()


@pytest.fixture
async def controller():
    sim = await StreamControllerSim(rate_hz=200.0).start()
    yield sim
    await sim.stop()


def robot_for(sim: StreamControllerSim, **settings) -> tuple[StreamRobot, list]:
    said: list[tuple[str, str]] = []
    robot = StreamRobot(
        RobotSettings(backend="stream", port=sim.bound_port, **settings),
        ARM,
        MonotonicClock(),
        report=lambda level, text: said.append((level, text)),
    )
    return robot, said


def test_the_line_format_is_in_configuration_and_checked() -> None:
    fmt = "SP {t:.3f};{q1:.2f};{q2:.2f};{q3:.2f};{q4:.2f};{q5:.2f};{q6:.2f}"
    settings = RobotSettings.from_mapping(
        {"backend": "stream", "port": 7100, "stream_format": fmt, "stream_units": "deg"}
    )
    line = format_setpoint(settings.stream_format, 1.5, np.radians([1, 2, 3, 4, 5, 6]), "deg")
    assert line == "SP 1.500;1.00;2.00;3.00;4.00;5.00;6.00"
    with pytest.raises(ConfigError, match="robot.stream_format"):
        RobotSettings.from_mapping({"backend": "stream", "port": 1, "stream_format": "{q1} {x}"})
    with pytest.raises(ConfigError, match="robot.port"):
        RobotSettings.from_mapping({"backend": "stream"})
    t, q = parse_measured("2.0, 10, 20, 30, 40, 50, 60;", "deg")
    assert t == 2.0 and np.allclose(np.degrees(q), [10, 20, 30, 40, 50, 60])
    for bad in ("1 2 3", "1 2 3 4 5 6 x", "1 2 3 4 5 6 nan"):
        with pytest.raises(ValueError):
            parse_measured(bad, "rad")


async def test_setpoints_go_out_within_the_limits_and_joints_come_back(controller) -> None:
    robot, said = robot_for(controller)
    await robot.connect()
    try:
        assert robot.status == 1
        np.testing.assert_allclose(robot.measured().q, controller.q, atol=1e-6)
        far = np.array([3.0, -4.0, 5.0, 6.0, -3.0, 9.0])  # out of range and a huge jump
        for i in range(50):  # one a cycle: each waited for at the controller
            robot.command(JointState.at_rest(0.0, far))
            await wait_for(lambda i=i: len(controller.setpoints) > i, 5.0, "the setpoint")
        await wait_for(lambda: len(controller.setpoints) >= 50, 5.0, "setpoints received")
        sent = np.array(controller.setpoints)
        assert np.all(sent >= ARM.q_min_rad - 1e-6) and np.all(sent <= ARM.q_max_rad + 1e-6)
        await wait_for(
            lambda: np.allclose(robot.measured().q, controller.q, atol=0.05), 5.0, "measure"
        )
    finally:
        await robot.disconnect()
    assert robot.status == 0


async def test_silence_is_a_fault_then_it_reconnects_with_backoff(controller) -> None:
    robot, said = robot_for(controller, silence_timeout_s=1.0, reconnect_initial_s=0.05)
    await robot.connect()
    try:
        controller.silent = True
        await wait_for(lambda: robot.status == -1, 5.0, "a fault after silence")
        assert "no measured joints" in (robot.fault or "")
        assert any(level == "error" for level, _ in said)
        controller.silent = False
        await wait_for(lambda: robot.status == 1, 10.0, "reconnected")
        assert robot.connections == 2
        controller.drop_clients()  # the cable pulled
        await wait_for(lambda: robot.status == -1, 5.0, "a fault after the drop")
        await wait_for(lambda: robot.status == 1, 10.0, "reconnected again")
    finally:
        await robot.disconnect()


async def test_nothing_listening_fails_connect_with_a_clear_error() -> None:
    robot = StreamRobot(
        RobotSettings(backend="stream", port=free_port(), connect_timeout_s=0.5),
        ARM,
        MonotonicClock(),
    )
    with pytest.raises(RobotLinkError, match="cannot connect"):
        await robot.connect()
    assert robot.status == -1 and "refused" in (robot.fault or "")
    await robot.disconnect()


async def test_the_daemon_drives_the_stream_backend_and_holds_on_silence(
    controller, daemon_factory
) -> None:
    config = make_config(
        params={"SiteM": 3, "RobotRX90": 1},
        robot={"backend": "stream", "port": controller.bound_port, "silence_timeout_s": 1.0},
        arm={"max_move_duration_s": 60.0},
    )
    d = await daemon_factory(config)
    assert d.state["RobotRX90"] == 0  # a real backend starts released (SPEC §6)
    d.state.set_params({"RobotRX90": 1}, "test")
    await wait_for(lambda: d.state["RX90_Stat"] == 1, 10.0, "RX90_Stat 1")
    target = np.radians([10.0, -55.0, 130.0, 5.0, 55.0, 5.0])
    # the control loop drives it (its first driven cycle resyncs to the measured joints,
    # which would abort a move order planned before it)
    await wait_for(lambda: d.robot.setpoints_sent > 0, 5.0, "the first setpoint")
    d.handle_move_order(MoveOrder(MOVE_JOINTS, tuple(target), 0.5), "test")
    await wait_for(lambda: np.allclose(controller.q, target, atol=1e-4), 20.0, "at the target")
    await wait_for(lambda: np.allclose(d.motion.measured.q, target, atol=1e-3), 5.0, "measured")
    controller.silent = True
    await wait_for(lambda: d.state["RX90_Stat"] == -1, 5.0, "RX90_Stat -1 on silence")
    await wait_for(lambda: d.state.latched, 5.0, "the robot_link hold")
    d.state.set_params({"RobotRX90": 0}, "test")
    await wait_for(lambda: d.state["RX90_Stat"] == 0, 10.0, "RX90_Stat 0 on release")


def test_stream_sim_and_the_daemon_as_programs(tmp_path) -> None:
    port = free_port()
    sim = Program("stream-sim", "--port", str(port), "--rate", "100")
    daemon = None
    try:
        sim.wait_line("real-time controller stand-in on")
        ports = {name: free_port() for name in ("ihm", "dreams")}
        cfg = ports_config(tmp_path / "cell.toml", ports)
        args = ("--robot", "stream", "--host", "127.0.0.1", "--port", str(port))
        daemon = Program("daemon", *args, "--config", str(cfg))
        daemon.wait_line("daemon running")
        assert rx90tui("ihm", "--config", str(cfg), "10 0 1 3 1 0 0 0 0 0 1 0").returncode == 0
        daemon.wait_line("stream: connected", 15.0)
        sim.wait_line("client .* connected", 5.0)
        sim.signal()
        assert sim.wait(20) == 0 and "Traceback" not in sim.text
        daemon.wait_line("stream link failed", 10.0)
    finally:
        if daemon is not None:
            daemon.stop()
        sim.stop()
    assert parse_config({"robot": {"backend": "stream", "port": port}}).robot.port == port


async def test_a_link_failure_during_a_move_ends_it_aborted_at_once(daemon_factory) -> None:
    """Issue 17 (12): the controller killed during a 3 s move: the move ends *aborted by the
    fault* at once (not carried on as commanded and reported finished)."""
    from rx90tui.core.events import MoveReported

    sim = await StreamControllerSim(rate_hz=200.0).start()
    config = make_config(
        params={"SiteM": 3, "RobotRX90": 1},
        robot={"backend": "stream", "port": sim.bound_port, "silence_timeout_s": 1.0},
        arm={"max_move_duration_s": 60.0},
    )
    d = await daemon_factory(config)
    seen: list = []
    d.bus.subscribe(lambda e: seen.append(e.payload), {MoveReported})
    d.state.set_params({"RobotRX90": 1}, "test")
    await wait_for(lambda: d.state["RX90_Stat"] == 1, 10.0, "RX90_Stat 1")
    await wait_for(lambda: d.robot.setpoints_sent > 0, 5.0, "the first setpoint")
    target = d.motion.measured.q + np.radians([60.0, 0, 0, 0, 0, 0])
    d.handle_move_order(MoveOrder(MOVE_JOINTS, tuple(target), 3.0), "test")
    await wait_for(lambda: d.motion.mode.value == "move", 5.0, "moving")
    await sim.stop()  # the controller goes away mid-move
    # the end's report (it reaches the loop a moment after the control thread's mode changes)
    await wait_for(
        lambda: any(e.outcome not in ("executed", "slowed") for e in seen), 5.0, "the move's end"
    )
    assert d.motion.mode.value == "hold"
    ends = [e for e in seen if e.outcome not in ("executed", "slowed")]
    assert [e.outcome for e in ends] == ["aborted"]
    assert "aborted by the fault" in (ends[0].description or "")
    commanded = d.motion.commanded.q.copy()
    await wait_for(lambda: d.state["RX90_Stat"] == -1, 5.0, "RX90_Stat -1")
    assert np.allclose(d.motion.commanded.q, commanded)  # the plan does not carry on
    assert abs(commanded[0] - target[0]) > np.radians(5.0)


async def test_releasing_the_link_is_no_fault(controller) -> None:
    """``RobotRX90`` = 0 closes the connection on purpose: the reader must not take our own
    close for the controller's ("stream link failed" as an ERROR at every clean stop)."""
    for _ in range(5):
        robot, said = robot_for(controller)
        await robot.connect()
        await wait_for(lambda r=robot: r.lines_received > 2, 5.0, "measured lines")
        await robot.disconnect()
        assert robot.status == 0 and robot.fault is None
        assert [text for level, text in said if level == "error"] == []
