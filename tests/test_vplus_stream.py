"""The V+ streaming program path (``[robot] teleop = "stream"``): the last check before a
setpoint leaves (a property: nothing out of range or faster than VMAX is ever sent), and the
backend streaming to the emulated program over a real pseudo-terminal."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm.model import ArmModel
from rx90tui.arm.robot import JointState, MoveRequest
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import JointLimits
from rx90tui.clock import MonotonicClock
from rx90tui.robots.limits import SetpointLimiter
from rx90tui.robots.settings import RobotSettings
from rx90tui.robots.vplus import VPlusRobot
from rx90tui.robots.vplus_protocol import stream_period_s, stream_setpoint_line
from rx90tui.sim.vplus_sim import VPlusEmulator
from tests.conftest import wait_for

ARM = ArmSettings()
LIMITS = JointLimits.from_settings(ARM)
LO_DEG, HI_DEG = np.asarray(ARM.joint_min_deg), np.asarray(ARM.joint_max_deg)
VMAX_DEG_S = np.asarray(ARM.vmax_deg_s)
#: %.3f on the wire: a sent value may differ from the limited one by half a thousandth
WIRE_DEG = 0.0005 + 1e-9

wild = st.floats(min_value=-20.0, max_value=20.0) | st.sampled_from(
    [float("nan"), float("inf"), -float("inf")]
)
steps = st.lists(
    st.tuples(st.lists(wild, min_size=6, max_size=6), st.floats(0.0, 1.0)),
    min_size=1,
    max_size=40,
)


def assert_within(sent: list[tuple[float, tuple[float, ...]]]) -> None:
    """Every sent setpoint within the ranges, every step within VMAX × its interval."""
    previous: tuple[float, np.ndarray] | None = None
    for t, values in sent:
        q = np.asarray(values)
        assert np.all(np.isfinite(q))
        assert np.all(q >= LO_DEG - WIRE_DEG) and np.all(q <= HI_DEG + WIRE_DEG), q
        if previous is not None:
            dt = t - previous[0]
            assert np.all(np.abs(q - previous[1]) <= VMAX_DEG_S * dt + 2 * WIRE_DEG), (q, dt)
        previous = (t, q)


@settings(max_examples=300, deadline=None)
@given(steps)
def test_no_streamed_setpoint_exceeds_the_ranges_or_vmax(sequence) -> None:
    limiter = SetpointLimiter(LIMITS)
    limiter.reset(ARM.start_pose_rad, 0.0)
    sent = [(0.0, tuple(ARM.start_pose_deg))]
    t = 0.0
    for values, dt in sequence:
        t += dt
        q = limiter.limit(np.asarray(values), t)
        line = stream_setpoint_line(np.degrees(q).tolist())  # exactly what goes on the wire
        sent.append((t, tuple(float(v) for v in line.split()[1:])))
    assert_within(sent)


@pytest.fixture
def streaming(request):
    emu = VPlusEmulator(baud=115200, powered=True, calibrated=True, power_press_s=0.05).start()
    said: list[tuple[str, str]] = []
    robot = VPlusRobot(
        RobotSettings(
            backend="vplus", device=emu.path, baud=115200, poll_period_s=0.05, teleop="stream"
        ),
        ARM,
        ArmModel(ARM),
        MonotonicClock(),
        report=lambda level, text: said.append((level, text)),
    )
    yield emu, robot, said
    emu.stop()


def setpoint(robot: VPlusRobot, q_rad) -> None:
    q = np.asarray(q_rad, dtype=float)
    robot.command(JointState(robot._clock.now(), q, np.zeros(6), np.zeros(6)))


async def test_teleoperation_streams_to_the_program_within_the_limits(streaming) -> None:
    emu, robot, said = streaming
    await robot.connect()
    try:
        # wild setpoints: out of range and far from the arm; only limited ones may leave
        for q in ([3.0, -4.0, 5.0, 6.0, -3.0, 5.0], [-3.0, 1.0, -1.0, -6.0, 3.0, -5.0]):
            setpoint(robot, q)
            await wait_for(lambda: robot.setpoints_streamed >= 3, 10.0, "setpoints streamed")
            n = robot.setpoints_streamed
            await wait_for(lambda n=n: robot.setpoints_streamed >= n + 3, 10.0, "more streamed")
        assert f"ex {robot.settings.stream_program}" in emu.commands
        assert any("streaming program" in text for _, text in said)
        assert_within(robot.sent_setpoints)
        # the program received exactly what was sent, and nothing else
        assert emu.stream_setpoints == [v for _, v in robot.sent_setpoints]
        # no faster than the line carries at this baud rate
        times = [t for t, _ in robot.sent_setpoints]
        fresh = [b - a for a, b in zip(times, times[1:], strict=False)]
        assert min(fresh) >= min(stream_period_s(115200), robot.settings.poll_period_s) * 0.99
        # the measured joints follow the program's J replies (the emulated arm)
        await wait_for(
            lambda: np.allclose(np.degrees(robot.measured().q), emu.joints_deg(), atol=0.5),
            5.0,
            "the measure from J replies",
        )
    finally:
        await robot.disconnect()
    assert "Q" in emu.commands and not emu.powered  # left the program, then power off


async def test_stop_reaches_the_program_first_and_a_move_order_leaves_it(streaming) -> None:
    emu, robot, _ = streaming
    await robot.connect()
    try:
        far = np.radians([60.0, -60.0, 135.0, 0.0, 60.0, 0.0])
        setpoint(robot, far)
        await wait_for(lambda: emu.moving or emu._stream_target is not None, 10.0, "streaming")
        robot.halt()
        await wait_for(lambda: "H" in emu.commands, 5.0, "the program's hold sent")
        j1 = emu.joints_deg()[0]
        assert abs(j1 - 60.0) > 1.0  # held short of the setpoint
        await wait_for(lambda: emu._stream_target is None, 5.0, "the program holds")
        # a move order: the program is left (Q) and the move runs as a monitor move
        robot.resume()
        target = np.radians([5.0, -60.0, 135.0, 0.0, 60.0, 0.0])
        before = len(emu.commands)  # connect's calibration probe was a `do move` too
        robot.move_order(MoveRequest(1, target, False, np.abs(target - robot.measured().q)))
        await wait_for(lambda: "do move #rxj" in emu.commands[before:], 10.0, "the monitor move")
        later = emu.commands[before:]
        assert "Q" in later and later.index("Q") < later.index("do move #rxj")
        await wait_for(
            lambda: abs(emu.joints_deg()[0] - 5.0) < 1e-3, 20.0, "the arm at the move's target"
        )
    finally:
        await robot.disconnect()
